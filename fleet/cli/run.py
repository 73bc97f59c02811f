"""``fleet run``: simulate a scenario, save the run, draw figures, print a result table."""

from __future__ import annotations

import sys
from pathlib import Path

from ..io.build import build_system
from ..io.guarantees import table_lines
from ..io.scenario import load_scenario


def _progress_bar(total: float, quiet: bool):
    """A tqdm bar on stderr over simulated seconds, or None when quiet/not a terminal."""
    if quiet or not sys.stderr.isatty():
        return None
    from tqdm import tqdm

    return tqdm(total=round(total, 6), unit="sim s", file=sys.stderr, dynamic_ncols=True, delay=0.5,
                bar_format="{l_bar}{bar}| {n:.2f}/{total:.2f} sim s [{elapsed}<{remaining}]")


def run_command(args) -> int:
    from ..io.dirlock import locked_dir
    from .outdir import prepare_out_dir, refuse_nested

    sc = load_scenario(args.scenario, args.overrides)
    build_system(sc)  # validate everything before touching the output directory
    out = Path(args.out)
    refuse_nested(out)  # RUN/figures as --out: a later --force on RUN would delete it
    with locked_dir(out):  # a second command on the same --out is refused (exit 2)
        prepare_out_dir(out, args.force)
        return _run_into(args, sc, out)


def _run_into(args, sc, out: Path) -> int:
    """Simulate ``sc`` and write its results into ``out`` (prepared and locked)."""
    from ..loop.simulation import simulate

    bar = _progress_bar(sc.cfg.simulation.duration, args.quiet)
    last = [0.0]

    def progress(t: float) -> None:
        if bar is None:
            return
        if t - last[0] >= 0.01 * sc.cfg.simulation.duration or t >= sc.cfg.simulation.duration:
            bar.update(t - last[0])
            last[0] = t

    on_sample = None
    scene = None
    if args.view:
        scene, on_sample = _live_view(sc, getattr(args, "view_rate", None))
    try:  # the live viewer is stopped however the run ends (normal end, Ctrl-C, an exception)
        try:
            result = simulate(sc, progress=progress, on_sample=on_sample)
        finally:
            if bar is not None:
                bar.close()
            if scene is not None:
                scene.finish()  # draws the last state
        result.save(out)
        faults: list[str] = []
        figures, notes = _outputs(args, result, out, faults)
        if not args.quiet:
            print_table(result.summary, out, figures)
            for line in notes:
                print(line)
        if scene is not None:
            _keep_viewer(scene)
    finally:
        if scene is not None:
            scene.close()
    if not result.ok:
        print(f"fleet: error: {result.error}; partial results saved in {out}", file=sys.stderr)
        return 1
    if faults:
        print(f"fleet: error: {faults[0]}", file=sys.stderr)
        return 1
    return 0


def _outputs(args, result, out: Path, faults: list[str]) -> tuple[list, list[str]]:
    """Figures and replay asked for; and one line for each one asked for but not written.

    A run that diverged or was interrupted still gets them, drawn from its
    finite samples (the replay stops at the last finite one); with fewer
    than two samples there is nothing to draw, and the lines say so. Figures
    that could not be drawn are a fault appended to ``faults`` (exit code 1).
    """
    figures: list = []
    notes: list[str] = []
    partial = not result.ok
    few = len(result.t) < 2
    if not args.no_plots:
        if few:
            notes.append(f"figures       not written: the run recorded {len(result.t)} sample(s), fewer than 2")
        else:
            from ..plots import FigureError, plot_run

            try:
                figures = plot_run(out, formats=("png", "svg") if args.svg else ("png",))
            except FigureError as exc:  # the run is saved; say which figures are missing, never silently
                figures = exc.written
                notes.append(f"figures       {len(exc.failed)} not drawn: {'; '.join(exc.failed)}")
                faults.append(f"{exc}; the run itself is saved in {out}")
    if args.replay:
        if few:
            notes.append(f"replay        not written: the run recorded {len(result.t)} sample(s), fewer than 2")
        else:
            from ..viewer import replay_from_run
            from ..viewer.replay import shrink_note

            cap = getattr(args, "replay_max_mb", None)
            info = replay_from_run(out, out / "replay.html", max_bytes=20_000_000 if cap is None else int(cap * 1e6))
            result.summary["replay_frames"] = info["frames"]
            result.summary["replay_bytes"] = info["bytes"]
            result.summary["replay_mesh_detail"] = info["mesh_detail"]
            note = shrink_note(info)
            if note:
                result.summary["replay_note"] = note
            result.save(out)
    if partial and not few and (figures or args.replay):
        t_end = float(result.t[-1])
        notes.append(f"partial       the figures{' and the replay' if args.replay else ''} show the "
                     f"{result.summary['status']} run up to its last recorded sample, t = {t_end:.4g} s")
    return figures, notes


def _live_view(sc, rate: float | None = None):
    """The live viewer (:class:`~fleet.viewer.drawer.LiveViewer`: a loopback server and a
    drawing process), which is also the ``on_sample`` to give ``simulate``."""
    from ..viewer.drawer import LiveViewer
    from ..viewer.feed import DEFAULT_RATE

    system, _ = build_system(sc)
    viewer = LiveViewer(system, DEFAULT_RATE if rate is None else rate)
    print(f"fleet: live viewer at {viewer.url} (loopback only, {viewer.period ** -1:g} frames/s)",
          file=sys.stderr, flush=True)
    return viewer, viewer


def _keep_viewer(scene) -> None:
    """Keep the live viewer up after the run until Ctrl-C (only when a person is there)."""
    try:
        if sys.stdin is not None and sys.stdin.isatty():
            import time

            print(f"fleet: viewer still at {scene.url}; press Ctrl-C to quit", file=sys.stderr, flush=True)
            while True:
                time.sleep(0.5)
    except KeyboardInterrupt:
        pass
    finally:
        scene.close()


def distance_classes(s: dict) -> list[str]:
    """Each distance class of a summary beside its radius: points (r), bodies (r_body), obstacles,
    own links (their r), and the joints' margin to their limits (the clearance, or 0 without
    ``[joint_limits]``); a class the run does not have is left out."""
    unit = s.get("length_unit", "m")
    out = [f"points {s['min_distance']:.4g} {unit} vs r = {s['avoidance_radius']:g}"]
    body = s.get("min_body_distance")
    if body:
        if body.get("agents"):
            (a, b), (ba, bb) = body["agents"], body["bodies"]
            out.append(f"bodies {body['value']:.4g} m vs r_body = {body['avoidance_radius']:g} "
                       f"({a} {ba} - {b} {bb}, t = {body['time']:.3g} s)")
        else:
            out.append("bodies: no pair checked")
    obstacle = s.get("min_obstacle_distance")
    if obstacle and obstacle.get("agent"):
        out.append(f"obstacles {obstacle['value']:.4g} m vs r = {obstacle['avoidance_radius']:g} "
                   f"({obstacle['agent']} {obstacle['body']} - {obstacle['obstacle']}, t = {obstacle['time']:.3g} s)")
    own = s.get("min_self_distance")
    if own and own.get("agent"):
        a, b = own["bodies"]
        out.append(f"own links {own['value']:.4g} m vs r = {own['avoidance_radius']:g} "
                   f"({own['agent']} {a} - {b}, t = {own['time']:.3g} s)")
    limit = s.get("min_joint_limit_margin")
    if limit and limit.get("agent"):
        floor = (f"clearance = {limit['clearance']:g}" if limit.get("clearance") is not None
                 else "the URDF limit (no [joint_limits] barrier)")
        out.append(f"joint limits {limit['value']:.4g} from a limit vs {floor} "
                   f"({limit['agent']} {limit['joint']} {limit['limit']}, t = {limit['time']:.3g} s)")
    return out


def print_table(s: dict, out: Path, figures) -> None:
    """The short result table at the end of a run."""
    ok = "yes" if s["collision_free"] else "NO"
    partial = s["status"] != "completed"
    if s["status"] == "diverged":
        ok = "NO (a diverged run is not certified)"
    lines = [
        f"run           {s['scenario']}  ({s['status']})",
        f"collision-free {ok}: {'; '.join(distance_classes(s))}",
        f"formation err {s['formation_error_initial']:.4g} -> {s['formation_error_final']:.4g} {s['length_unit']}",
    ]
    tr = s.get("tracking")
    if tr:  # a moving target: the master's distance to it
        ff = "on" if tr["feedforward"] else "off"
        lines.append(f"target        moving ({tr['interpolation']}, feedforward {ff}): ||x_1 - x*|| "
                     f"mean {tr['error_mean']:.4g}, max {tr['error_max']:.4g}, final {tr['error_final']:.4g} "
                     f"{s['length_unit']}")
    if s.get("engine", "pinocchio") != "pinocchio":
        lines.append(f"engine        {s['engine']} integrated the plant")
    lines += table_lines(s)
    lines.append("observer      agent        late max ||e||   bound")
    within = s.get("observer_error_within_bound") or [None] * len(s["agents"])
    for a, late, bound, ok in zip(s["agents"], s["observer_error_late_max"], s["observer_error_bound"], within,
                                  strict=False):
        b = "-" if bound is None else f"{bound:.4g}"
        tol = s.get("observer_error_bound_tolerance", 0.0)
        mark = "" if bound is None else ("  ok" if late <= bound else f"  ok (within tolerance {tol:g})"
                                         if ok else f"  EXCEEDS (tolerance {tol:g})")  # ok: the summary's judgement
        if partial and bound is not None:  # the bound is about the whole run, not a partial one
            mark = f"  (not judged: run {s['status']})"
        lines.append(f"              {a['name']:<12} {late:>14.4g}   {b}{mark}")
    lines.append(
        f"time          {s['sim_time_s']:.4g} s simulated in {s['wall_time_s']:.3g} s wall "
        f"(real-time factor {s['real_time_factor']:.3g}, {s['integrator']}, {s['evaluations']} evaluations)"
    )
    sup = s.get("supervisor")
    if sup is not None:  # sampled runs: the controller's supervisor (fleet.controller.supervisor)
        first = sup["faults"][0] if sup["faults"] else None
        lines.append(f"supervisor    {sup['trips']} trips" + (
            f"; first at t = {first['time']:.4g} s, agent '{first['agent']}': {first['reason']}" if first else ""))
    if s.get("warning"):
        lines.append(f"warning       {s['warning']}")
    saved = f"saved         {out}/summary.json, trajectory.npz"
    lines.append(saved + (f", {len(figures)} figures in {out}/figures" if figures else ""))
    if s.get("replay_frames"):
        lines.append(f"replay        {out}/replay.html ({s['replay_frames']} frames, {s['replay_bytes'] / 1e6:.1f} MB)")
        if s.get("replay_note"):
            lines.append(f"              {s['replay_note']}")
    print("\n".join(lines))
