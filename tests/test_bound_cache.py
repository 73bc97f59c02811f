"""fleet/io/bound_cache.py: the certified σ_min of a model is searched once per model and version of the
search, then read from disk; any change to the model is a new key."""

from __future__ import annotations

import json

import numpy as np
import pytest

from fleet.io import bound_cache
from fleet.robot.robot import Robot


def test_the_second_run_reads_the_answer_and_a_changed_model_searches_again(tmp_path):
    rb = Robot.load("two_link_arm")
    calls = []

    def search(value):
        def run():
            calls.append(value)
            return value
        return run

    assert bound_cache.cached_sigma_min(rb.model, 100, search(0.02), root=tmp_path) == 0.02
    assert bound_cache.cached_sigma_min(rb.model, 100, search(99.0), root=tmp_path) == 0.02  # from disk
    assert calls == [0.02]
    assert bound_cache.cached_sigma_min(rb.model, 200, search(0.03), root=tmp_path) == 0.03  # other budget
    heavier = rb.model.copy()
    heavier.armature = np.full(heavier.nv, 0.1)
    assert bound_cache.cached_sigma_min(heavier, 100, search(0.12), root=tmp_path) == 0.12  # other model
    assert bound_cache.cached_sigma_min(heavier, 100, search(None), root=tmp_path) == 0.12
    assert calls == [0.02, 0.03, 0.12]
    # "not proved" is an answer too (a Kinova's full budget is not paid twice)
    other = rb.model.copy()
    other.armature = np.full(other.nv, 0.2)
    assert bound_cache.cached_sigma_min(other, 100, search(None), root=tmp_path) is None
    assert bound_cache.cached_sigma_min(other, 100, search(0.5), root=tmp_path) is None
    assert len(json.loads((tmp_path / bound_cache.FILE).read_text())) == 4
    assert [p.name for p in tmp_path.iterdir()] == [bound_cache.FILE]  # no temporary file left


@pytest.mark.parametrize("text", ["not json", "[1, 2]", '{"k": {"sigma_min": -1.0}}'])
def test_a_broken_or_foreign_cache_file_is_ignored(tmp_path, text):
    rb = Robot.load("two_link_arm")
    (tmp_path / bound_cache.FILE).write_text(text)
    assert bound_cache.cached_sigma_min(rb.model, 100, lambda: 0.02, root=tmp_path) == 0.02
    key = bound_cache.model_key(rb.model, 100)
    assert json.loads((tmp_path / bound_cache.FILE).read_text())[key] == {"sigma_min": 0.02}


def test_a_forged_entry_is_not_taken_for_a_bound(tmp_path):
    """An entry that is not a finite number > 0 (or null) is recomputed, not trusted."""
    rb = Robot.load("two_link_arm")
    key = bound_cache.model_key(rb.model, 100)
    (tmp_path / bound_cache.FILE).write_text(json.dumps({key: {"sigma_min": "0.5"}}))
    assert bound_cache.cached_sigma_min(rb.model, 100, lambda: 0.02, root=tmp_path) == 0.02
