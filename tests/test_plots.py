"""Figures of a run: every file written, valid, non-blank; SVG; bad run directories."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.image import imread

from fleet.errors import FleetError, RunDirectoryError
from fleet.io.results import RunData
from fleet.plots import figure_names, plot_run

R_AVOID, R_SENSE = 10.0, 15.0  # [units], the paper's r and R


def _spiral(t: np.ndarray, n: int, start: np.ndarray, radii: tuple[float, float], dim: int):
    """Agent 0 slides from ``start`` to the origin; the others spiral in around it. (T, n, dim)"""
    master = np.outer(np.exp(-t), start[:dim])
    x = np.repeat(master[:, None, :], n, axis=1)
    for k in range(1, n):
        grow = 1.0 + 0.15 * np.sin(1.7 * k)  # agents at slightly different radii
        rho = radii[1] * grow + (radii[0] - radii[1]) * grow * np.exp(-(0.5 + 0.1 * k) * t)
        phase = 2 * np.pi * (k - 1) / (n - 1) + 0.4 * t
        x[:, k, 0] += rho * np.cos(phase)
        x[:, k, 1] += rho * np.sin(phase)
        if dim == 3:
            x[:, k, 2] += 0.3 * rho * np.sin(phase + 0.5)
    return x


def _arrays(t: np.ndarray, x: np.ndarray, sizes: list[int], r: float, R: float, rng):
    """Diagnostics of a fake run: decaying observer errors with jumps, decreasing V_col."""
    T, n = x.shape[:2]
    rate = rng.uniform(2.0, 4.0, n)
    jumps = t[:, None] - np.floor(t[:, None] / 2.5) * 2.5  # a disturbance jump every 2.5 s
    e_norm = rng.uniform(1.0, 3.0, n) * np.exp(-rate * jumps)
    e_norm[t < 2.5] = (rng.uniform(3.0, 6.0, n) * np.exp(-np.outer(t, rate)))[t < 2.5]
    i, j = np.triu_indices(n, 1)
    dist = np.linalg.norm(x[:, i] - x[:, j], axis=-1)
    with np.errstate(divide="ignore"):
        v_ij = np.clip((dist**2 - R**2) / (dist**2 - r**2), None, 0.0) ** 2
    V_col = v_ij.sum(axis=1) + 40.0 * np.exp(-2.0 * t)
    d = [np.tile(rng.uniform(-3, 3, s), (T, 1)) for s in sizes]
    d_hat = [dk * (1 - np.exp(-3.0 * t))[:, None] for dk in d]
    tau = [np.column_stack([(20 + 2 * k) * np.exp(-t) * np.cos((q + 1) * t + k)
                            for q in range(s)]) for k, s in enumerate(sizes)]
    arrays = {
        "t": t, "x": x, "points": x.copy(), "point_owner": np.arange(n),
        "e_norm": e_norm, "V_col": V_col,
        "formation_error": np.linalg.norm(x - x[:, :1], axis=-1).sum(axis=1),
        "min_distance": dist.min(axis=1, initial=np.inf), "target": np.zeros(x.shape[2]),
        "edges": np.column_stack([np.arange(n - 1), np.arange(1, n)]),
    }
    return arrays, {"tau": tau, "d": d, "d_hat": d_hat}


def _summary(n: int, sizes: list[int], **extra) -> dict:
    return {
        "agents": [{"name": f"a{k + 1}", "robot": "planar_point_mass", "nv": s}
                   for k, s in enumerate(sizes)],
        "avoidance_radius": R_AVOID, "sensing_radius": R_SENSE,
        "observer_error_bound": [6.5] * (n - 1) + [None],
        "observers": ["simple"] * n, "collision_free": True, "min_distance": 11.0,
        "formation_space": "joint", "dt": 1e-3, "integrator": "rk4", **extra,
    }


def planar_run(n: int = 4, samples: int = 800) -> RunData:
    """The paper's setting: n point masses in the plane, unitless, simple DO."""
    rng = np.random.default_rng(0)
    t = np.linspace(0.0, 10.0, samples)
    ring = max(18.0, 1.6 * (n - 1) * R_AVOID / (2 * np.pi))  # final radius, neighbours > r apart
    x = _spiral(t, n, np.array([50.0, 50.0]), (ring + 60.0, ring), 2)
    arrays, agent = _arrays(t, x, [2] * n, R_AVOID, R_SENSE, rng)
    arrays["V_col"] = np.minimum.accumulate(arrays["V_col"])  # simple DO: non-increasing
    return RunData(_summary(n, [2] * n, length_unit="units"), arrays, agent)


def task_run() -> RunData:
    """3-D task space [m], arms of 6 and 7 joints, two avoidance points each, limits on."""
    rng = np.random.default_rng(1)
    t = np.linspace(0.0, 8.0, 600)
    sizes = [6, 7, 6, 7]
    x = _spiral(t, 4, np.array([0.6, 0.4, 0.5]), (1.2, 0.5), 3)
    x += np.array([0.0, 0.0, 0.4])  # work at table height
    arrays, agent = _arrays(t, x, sizes, 0.25, 0.4, rng)
    arrays["target"] = np.array([0.0, 0.0, 0.4])
    arrays["e_norm"] += 0.5 * np.abs(np.sin(np.outer(t, [1.0, 2.0, 1.5, 2.5])))  # bounded
    arrays["V_col"] += 2.0 * np.exp(-(((t - 3.0) / 0.3) ** 2))  # advanced DO: may increase
    arrays["points"] = np.concatenate([x, x + np.array([0.0, 0.0, -0.3])], axis=1)  # + elbows
    arrays["point_owner"] = np.concatenate([np.arange(4), np.arange(4)])
    summary = _summary(4, sizes, formation_space="task", avoidance_radius=0.25,
                       sensing_radius=0.4, observers=["advanced"] * 4,
                       observer_error_bound=[2.0, 2.0, 2.5, 2.5],
                       torque_limits=[[30.0] * s for s in sizes])
    for a in summary["agents"]:
        a["robot"] = "ur5" if a["nv"] == 6 else "panda"
    return RunData(summary, arrays, agent)


def _check_png(path) -> None:
    assert path.stat().st_size > 10_000, f"{path.name} is only {path.stat().st_size} bytes"
    img = imread(path)
    h, w = img.shape[:2]
    assert 400 <= h <= 1500 and 600 <= w <= 1500, f"{path.name} is {w}x{h} px"
    assert img[..., :3].std() > 0.05, f"{path.name} looks blank"


@pytest.mark.parametrize("make", [planar_run, task_run], ids=["planar", "task3d"])
def test_every_figure_is_written_valid_and_not_blank(tmp_path, make):
    run_dir = tmp_path / "run"
    make().save(run_dir)
    written = plot_run(run_dir)
    expected = [run_dir / "figures" / f"{name}.png" for name in figure_names()]
    assert written == expected
    for path in expected:
        _check_png(path)


def test_figure_names_are_the_seven_stems():
    assert figure_names() == ["trajectories", "distances", "observer_errors", "torques",
                              "formation_error", "lyapunov", "bounds"]


def test_svg_and_png_together(tmp_path):
    written = plot_run(planar_run(samples=200), tmp_path / "figs", formats=("png", "svg"))
    assert len(written) == 2 * len(figure_names())
    for path in written:
        assert path.is_file()
        if path.suffix == ".svg":
            head = path.read_text()[:400]
            assert "<svg" in head or "<?xml" in head


def test_many_agents_and_pairs(tmp_path):
    run = planar_run(n=64, samples=300)
    written = plot_run(run, tmp_path, snapshots=2)
    for path in written:
        _check_png(path)


def test_in_memory_run_needs_out_dir():
    with pytest.raises(RunDirectoryError, match="out_dir"):
        plot_run(planar_run(samples=50))


def test_directory_without_a_run(tmp_path):
    with pytest.raises(RunDirectoryError, match="holds no run"):
        plot_run(tmp_path)
    with pytest.raises(RunDirectoryError, match="does not exist"):
        plot_run(tmp_path / "missing")


def test_bad_format_and_snapshot_count(tmp_path):
    with pytest.raises(FleetError, match="png, svg, pdf"):
        plot_run(planar_run(samples=50), tmp_path, formats=("gif",))
    with pytest.raises(FleetError, match="snapshots"):
        plot_run(planar_run(samples=50), tmp_path, snapshots=0)


def test_missing_arrays_give_a_placeholder_not_an_error(tmp_path):
    run = planar_run(samples=100)
    del run.arrays["V_col"], run.arrays["e_norm"]
    run.agent_arrays.pop("d")
    written = plot_run(run, tmp_path)
    assert all(p.is_file() for p in written)


def test_diverged_run_with_non_finite_tail(tmp_path):
    run = planar_run(samples=200)
    for key in ("x", "points", "e_norm", "formation_error", "min_distance"):
        run.arrays[key][150:] = np.nan
    run.arrays["V_col"][150:] = np.inf
    run.arrays["V_col"][:150] = 0.0  # no pair within R before the failure
    run.agent_arrays["tau"][2][150:] = np.inf
    for path in plot_run(run, tmp_path):
        _check_png(path)


def test_single_agent_run(tmp_path):
    run = planar_run(n=1, samples=100)
    assert all(p.is_file() for p in plot_run(run, tmp_path))


def test_the_lyapunov_panel_of_a_sampled_run_names_its_bounds():
    """A sampled run: V_col(0) is labelled the continuous-time law's bound, and a run certificate that
    holds draws its V_cert,max; a continuous run has neither note."""
    import matplotlib.pyplot as plt

    from fleet.plots.bounds import _lyapunov_panel

    ctx = type("Ctx", (), {"t": np.linspace(0.0, 1.0, 11), "stride": 1})()
    v = np.linspace(2.0, 1.0, 11)
    labels = {}
    for name, th in (("continuous", {"V_col_bound": 2.0}),
                     ("sampled", {"V_col_bound": 2.0, "sampled": {"control_rate": 1000.0, "run_certificate": {
                         "holds": True, "V_cert_max": 2.0000004}}})):
        fig, ax = plt.subplots()
        _lyapunov_panel(ctx, ax, th, v)
        labels[name] = [t.get_text() for t in ax.get_legend().get_texts()]
        plt.close(fig)
    assert not any("continuous-time" in x or "certificate" in x for x in labels["continuous"])
    assert any("continuous-time law" in x for x in labels["sampled"])
    assert any("run certificate" in x and "2.0000004" in x for x in labels["sampled"])
