"""Bad input to the reach certificate's API (fleet/controller/reach_certificate.py,
fleet/mathematics/reach_bound.py): each refused with a FleetError whose message names the value and what is
valid; the good input next to it is accepted."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from helpers import DEMOS

from fleet.controller.reach_certificate import ReachCertificate
from fleet.errors import FleetError
from fleet.io.fleet_spec import build_fleet_spec
from fleet.io.scenario import load_scenario
from fleet.mathematics.reach_bound import ArmConstants

GOOD = {"sigma": 0.05, "gamma": [30.0, 80.0], "L_g": 12.0, "d_sup": 1.0}


@pytest.fixture(scope="module")
def spec():
    """The two-link demo's fleet (without its bodies: the checks are on the constants): 4 agents of nv = 2."""
    return build_fleet_spec(load_scenario(DEMOS / "two_link_fleet.toml", ["bodies.enabled=false"]))[0]


def test_good_constants_are_kept_as_floats_and_a_read_only_gamma():
    c = ArmConstants(**{**GOOD, "sigma": 1, "d_sup": np.float64(0.0)})
    assert c.sigma == 1.0 and isinstance(c.sigma, float) and c.d_sup == 0.0
    assert c.gamma.dtype == float and not c.gamma.flags.writeable
    assert dataclasses.replace(c, d_sup=2.0).d_sup == 2.0


@pytest.mark.parametrize("key, value, says", [
    ("sigma", 0.0, "sigma must be a finite number > 0"),
    ("sigma", -1.0, "sigma must be a finite number > 0"),
    ("sigma", math.nan, "sigma must be a finite number > 0"),
    ("sigma", math.inf, "sigma must be a finite number > 0"),
    ("sigma", "0.1", "sigma must be a finite number > 0"),
    ("d_sup", math.nan, "d_sup must be a finite number >= 0"),
    ("d_sup", -0.5, "d_sup must be a finite number >= 0"),
    ("d_sup", None, "d_sup must be a finite number >= 0"),
    ("L_g", -1.0, "L_g must be a finite number >= 0"),
    ("L_g", math.inf, "L_g must be a finite number >= 0"),
    ("gamma", [[1.0, 2.0]], "gamma must be a vector (nv,)"),
    ("gamma", [], "gamma must be a vector (nv,)"),
    ("gamma", 3.0, "gamma must be a vector (nv,)"),
    ("gamma", [1.0, math.nan], "gamma must be a vector (nv,)"),
    ("gamma", [1.0, math.inf], "gamma must be a vector (nv,)"),
    ("gamma", [1.0, 0.0], "gamma must be a vector (nv,)"),
    ("gamma", ["a", "b"], "gamma must be a vector (nv,)"),
])
def test_bad_arm_constants_are_refused_naming_the_value(key, value, says):
    with pytest.raises(FleetError) as err:
        ArmConstants(**{**GOOD, key: value})
    assert says in str(err.value) and repr(value) in str(err.value)


def test_the_certificate_takes_one_set_of_constants_per_agent_with_gamma_of_its_nv(spec):
    good = [ArmConstants(**GOOD)] * spec.N
    assert ReachCertificate(spec, 0.002, good).constants == tuple(good)
    cases = [
        (good[:3], "4 agents need 4 ArmConstants", "got 3"),
        (good + good[:1], "4 agents need 4 ArmConstants", "got 5"),
        (good[0], "4 agents need 4 ArmConstants", "one ArmConstants, not a list"),
        (None, "4 agents need 4 ArmConstants", "NoneType"),
        (good[:3] + [dict(GOOD)], "constants[3] (agent 'a4') must be ArmConstants", "got dict"),
        (good[:1] + [ArmConstants(**{**GOOD, "gamma": [1.0, 2.0, 3.0]})] + good[2:],
         "constants[1].gamma (agent 'a2') has 3 entries", "nv = 2"),
    ]
    for constants, says, got in cases:
        with pytest.raises(FleetError) as err:
            ReachCertificate(spec, 0.002, constants)
        assert says in str(err.value) and got in str(err.value)


@pytest.mark.parametrize("period", [0.0, -0.001, math.nan, math.inf, None, "0.002", True])
def test_a_period_that_is_not_a_finite_positive_number_is_refused(spec, period):
    with pytest.raises(FleetError, match=r"the period must be a finite number > 0 \[s\], got"):
        ReachCertificate(spec, period, [ArmConstants(**GOOD)] * spec.N)


@pytest.mark.parametrize("delays", [(-1, 0), (0, 1.5), (True, 0)])
def test_delays_that_are_not_whole_numbers_of_ticks_are_refused(spec, delays):
    with pytest.raises(FleetError, match="delays must be whole numbers of ticks >= 0"):
        ReachCertificate(spec, 0.002, [ArmConstants(**GOOD)] * spec.N, *delays)


@pytest.mark.parametrize("d_sup", [math.nan, -1.0, [1.0, 1.0, math.inf, 1.0]])
def test_a_real_cells_bad_disturbance_bound_is_refused_when_its_constants_are_made(spec, d_sup):
    """certified_arm_constants(spec.agents, d_sup) (docs/controller.md) passes the caller's d̄ to ArmConstants."""
    from fleet.io.sampled import certified_arm_constants

    with pytest.raises(FleetError, match="d_sup must be a finite number >= 0"):
        certified_arm_constants(spec.agents, d_sup)
