"""The ``fleet`` command line (also ``python -m fleet``).

Exit codes: 0 success, 2 invalid input (one message on stderr, no traceback),
1 a run that failed or was interrupted (partial results saved).
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from ..errors import FleetError, RunDirectoryError
from .interrupt import sigterm_as_interrupt

EXAMPLES = """\
examples:
  fleet run demos/paper_advanced_do.toml --out runs/advanced
  fleet run demos/ur5_fleet.toml --out runs/ur5 --replay
  fleet run demos/paper_simple_do.toml --out runs/b20 --set control.b=20 --set observer.s=40
  fleet run demos/two_link_fleet.toml --out runs/live --view
  fleet check demos/mixed_fleet.toml
  fleet plot runs/advanced
  fleet replay runs/ur5 --out runs/ur5/replay_small.html --max-mb 5
  fleet robots
  fleet bench --quick
  fleet sweep demos/paper_simple_do.toml --vary control.b=5,10,20 --seeds 0:10 --out runs/sweeps/b

'fleet COMMAND --help' tells more about each command.
"""

RUN_HELP = """\
Simulate SCENARIO and save the run in --out DIR: summary.json, trajectory.npz,
figures/*.png (unless --no-plots) and replay.html (with --replay). A run that
diverges or is interrupted (Ctrl-C) is saved too, and exits with 1.

examples:
  fleet run demos/paper_advanced_do.toml --out runs/advanced
  fleet run demos/ur5_fleet.toml --out runs/ur5 --replay
  fleet run demos/paper_simple_do.toml --out runs/b20 --set control.b=20 --set observer.s=40
  fleet run demos/two_link_fleet.toml --out runs/live --view
  fleet run demos/paper_simple_do.toml --out runs/b20 --force     # replace that run
"""

CHECK_HELP = """\
Validate SCENARIO (with its --set overrides) as 'fleet run' would, without
running it: every key, the robots and frames, shapes, the graph, the initial
distances. Prints one 'ok' line (agents, space, edges, observer, duration) and
exits 0; an invalid scenario gets one error line naming the file, the key, the
value and what would be valid, and exit code 2. A visual mesh that cannot be
found or read is reported as a warning (the viewer then draws a sphere).

examples:
  fleet check demos/mixed_fleet.toml
  fleet check demos/paper_simple_do.toml --set control.b=20
"""

SWEEP_HELP = """\
Run SCENARIO for every combination of the --vary values and every seed, on a
local Dask cluster (or --scheduler), into --out DIR: results.jsonl (one row per
run), a table and figures. Rerunning into the same DIR resumes. See docs/sweeps.md.

examples:
  fleet sweep demos/paper_simple_do.toml --vary control.b=5,10,20 --seeds 0:20 --out runs/sweeps/b
  fleet sweep demos/two_link_fleet.toml --vary observer.s=10,20 --vary control.k=5,10 --out runs/sweeps/sk
"""


def _bench_help() -> str:
    """Help of 'fleet bench', listing the cases of benchmarks/cases.toml (read as text, cheaply)."""
    import tomllib

    package = Path(__file__).resolve().parent.parent  # fleet/
    names: list[str] = []
    for path in (package.parent / "benchmarks" / "cases.toml", package / "bench_data" / "cases.toml"):
        try:
            names = [c["name"] for c in tomllib.loads(path.read_text(encoding="utf-8")).get("case", [])]
            break
        except (OSError, ValueError, KeyError, TypeError):
            continue
    from ..bench.ticks import TICK_CASES  # (numpy only)

    # BODY_CASES, .cell, TRACKING_CASES, .reach.REACH_CASES
    names += [*TICK_CASES, "bodies", "ur5_fleet_bodies", "cell", "ur5_circle_tracking", "reach_ur5_fleet"]
    listed = ", ".join(names)
    return f"""\
Time every case of benchmarks/cases.toml with each integrator (rk4 'NAME/rk4',
semi-implicit Euler 'NAME/sie') against the floor, the bare cost of the
Pinocchio calls it needs, and one FleetController tick (tick_* cases) against
the same floor; print a table, check the targets of README.md, and
write the JSON report to --json FILE (default runs/bench.json; the directory is
created). Exit 1 if a case fails.

cases: {listed}

examples:
  fleet bench --quick                       # smoke test, 10-30 s, runs/bench_quick.json
  fleet bench --case ur5_4 --case pm_64/sie --json runs/bench_ur5.json
"""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # exit 2 with one line, like every user error
        self.print_usage(sys.stderr)
        raise FleetError(f"{self.prog}: {message}")


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(
        prog="fleet",
        description="Cooperative collision-free control of Lagrangian multi-agent formations.",
        epilog=EXAMPLES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    raw = argparse.RawDescriptionHelpFormatter
    run = sub.add_parser("run", help="simulate a scenario and save its results", description=RUN_HELP,
                         formatter_class=raw)
    run.add_argument("scenario", help="scenario .toml file")
    run.add_argument("--out", required=True, help="output directory (must not hold a run unless --force)")
    run.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                     help="override a scenario value, e.g. control.b=20 or 'agents[0].q0=[1, 2]'")
    run.add_argument("--force", action="store_true", help="overwrite an existing run in --out")
    run.add_argument("--replay", action="store_true", help="also write DIR/replay.html (Meshcat)")
    run.add_argument("--replay-max-mb", type=_positive_float, default=None, metavar="MB",
                     help="size cap of replay.html in MB (default 20); frames are subsampled to fit, and meshes "
                          "decimated when they alone take more than 60 %% of it")
    run.add_argument("--view", action="store_true", help="live Meshcat viewer on 127.0.0.1 while running")
    run.add_argument("--view-rate", type=_positive_float, default=None, metavar="HZ",
                     help="frames per second sent to the live viewer (default 20)")
    run.add_argument("--no-plots", action="store_true", help="skip DIR/figures")
    run.add_argument("--svg", action="store_true", help="also write SVG figures")
    run.add_argument("--quiet", action="store_true", help="no progress bar or result table")

    chk = sub.add_parser("check", help="validate a scenario without running it", description=CHECK_HELP,
                         formatter_class=raw)
    chk.add_argument("scenario", help="scenario .toml file")
    chk.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                     help="override a scenario value, as for 'fleet run'")

    sub.add_parser("robots", help="list loadable robots", formatter_class=raw,
                   description="Every robot name a scenario's 'robot' key accepts: the URDFs of robots/ and the "
                   "fixed-base robots of example-robot-data, with their kind (fixed-base arm, dual-arm torso, hand, "
                   "mobile manipulator...), nq, nv, the number of frames and the frame tracked by default (task "
                   "space, no 'frame' key); then notes (a name example-robot-data maps to another robot's URDF), "
                   "the fixed-base robots fleet refuses and why, and the floating-base ones it does not "
                   "support. Any .urdf path works too.")

    plot = sub.add_parser("plot", help="redraw the figures of a saved run",
                          description="Redraw RUN_DIR/figures/*.png from RUN_DIR/summary.json and trajectory.npz.")
    plot.add_argument("run_dir", help="a directory written by 'fleet run'")
    plot.add_argument("--svg", action="store_true", help="also write SVG figures")

    rep = sub.add_parser("replay", help="write RUN_DIR/replay.html from a saved run", formatter_class=raw,
                         description="Write a self-contained Meshcat animation of a saved run (opens offline; "
                         "frames are subsampled to stay under --max-mb).\n\nexamples:\n"
                         "  fleet replay runs/ur5 --force\n"
                         "  fleet replay runs/ur5 --out runs/ur5/small.html --max-mb 5")
    rep.add_argument("run_dir", help="a directory written by 'fleet run'")
    rep.add_argument("--out", help="html file (default RUN_DIR/replay.html)")
    rep.add_argument("--force", action="store_true", help="overwrite an existing replay")
    rep.add_argument("--max-mb", type=_positive_float, default=20.0, metavar="MB",
                     help="size cap of the file in MB (default 20); frames are subsampled to fit, and meshes "
                          "decimated when they alone take more than 60 %% of it")

    bench = sub.add_parser("bench", help="measure speed against the bare Pinocchio cost", description=_bench_help(),
                           formatter_class=raw)
    bench.add_argument("--quick", action="store_true",
                       help="a smoke test (about 10-30 s): one case of each kind, short runs; its report goes "
                            "to runs/bench_quick.json")
    bench.add_argument("--case", action="append", default=[], metavar="NAME[/rk4|/sie]",
                       help="run only this case (repeatable); the cases are listed above")
    bench.add_argument("--json", default=None, metavar="FILE",
                       help="where to write the JSON report (default runs/bench.json; with --quick "
                            "runs/bench_quick.json)")

    sw = sub.add_parser("sweep", help="parameter sweep / Monte Carlo on Dask (docs/sweeps.md)",
                        description=SWEEP_HELP, formatter_class=raw)
    sw.add_argument("scenario", help="scenario .toml file")
    sw.add_argument("--vary", action="append", default=[], metavar="KEY=V1,V2,...",
                    help="values of one key (TOML syntax); several --vary make a cartesian product")
    sw.add_argument("--seeds", default="0:1",
                    help="range A:B of seeds (B excluded) or a list 1,2,5; each seed sets "
                    "simulation.seed and draws random initial configurations")
    sw.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                    help="override a scenario value for every run")
    sw.add_argument("--workers", type=int, default=None, metavar="N",
                    help="worker processes of the local cluster (default: one per CPU)")
    sw.add_argument("--scheduler", metavar="ADDRESS",
                    help="a running Dask scheduler, e.g. tcp://10.0.0.5:8786 (default: a local cluster)")
    sw.add_argument("--out", required=True, metavar="DIR", help="sweep directory; rerunning into it resumes the sweep")
    sw.add_argument("--force", action="store_true", help="delete the sweep found in --out and start over")
    sw.add_argument("--no-randomize", action="store_true",
                    help="keep the scenario's initial configurations (seeds then only set simulation.seed)")
    sw.add_argument("--quiet", action="store_true", help="no progress bar or result table")
    return p


def main(argv: list[str] | None = None) -> int:
    """Entry point of the console script; returns the exit code."""
    import warnings

    warnings.showwarning = _show_warning
    try:
        args = build_parser().parse_args(argv)
        with sigterm_as_interrupt():  # SIGTERM saves the partial run, as Ctrl-C does
            return _dispatch(args)
    except FleetError as exc:
        print(f"fleet: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print("fleet: interrupted", file=sys.stderr)
        return 1
    except BrokenPipeError:
        return 1
    except MemoryError:
        print(f"fleet: error: out of memory{_memory_limit_hint()}", file=sys.stderr)
        return 1
    except (ImportError, OSError) as exc:
        if not _while_importing(exc):
            raise
        print(f"fleet: error: a library could not be loaded ({type(exc).__name__}: {_first_line(exc)})"
              f"{_memory_limit_hint()}", file=sys.stderr)
        return 1


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0][:200] if text else ""


def _while_importing(exc: BaseException) -> bool:
    """Whether ``exc`` is a library that could not load: an ImportError, or the OSError of a
    ``dlopen`` (``ctypes.CDLL``, as llvmlite loads itself: no errno, a shared object named)."""
    if isinstance(exc, ImportError):
        return True
    return getattr(exc, "errno", None) is None and ("shared object" in str(exc) or ".so" in str(exc))


def _memory_limit_hint() -> str:
    """'; the address-space limit ...' when ``ulimit -v`` caps this process (the usual cause), else ''."""
    import resource

    soft, _ = resource.getrlimit(resource.RLIMIT_AS)
    if soft == resource.RLIM_INFINITY:
        return ""
    return (f"; this process is limited to {soft / 2**20:.0f} MiB of address space (ulimit -v "
            f"{soft // 1024}): raise the limit, e.g. 'ulimit -v unlimited'")


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"need a number > 0, got {text!r}")
    return value


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """Warnings as one line ``fleet: warning: ...`` on stderr (no file/line of the code)."""
    print(f"fleet: warning: {message}", file=sys.stderr if file is None else file)


def _dispatch(args) -> int:
    cmd = args.command
    if cmd == "robots":
        return _robots()
    if cmd == "check":
        return _check(args)
    if cmd == "run":
        from .run import run_command

        return run_command(args)
    if cmd == "plot":
        from ..io.dirlock import locked_run
        from ..plots import plot_run

        with locked_run(args.run_dir):  # not while a 'fleet run --force' rewrites it
            files = plot_run(args.run_dir, formats=("png", "svg") if args.svg else ("png",))
        for f in files:
            print(f)
        return 0
    if cmd == "replay":
        from ..viewer import replay_from_run

        out = Path(args.out) if args.out else Path(args.run_dir) / "replay.html"
        if out.is_dir():
            raise RunDirectoryError(f"--out '{out}' is a directory; give the name of an .html file")
        if out.exists() and not args.force:
            made = " (written by 'fleet run --replay')" if not args.out else ""
            raise RunDirectoryError(
                f"'{out}' exists{made}; open it in a browser as it is, pass --force to write it again, "
                "or --out FILE to write another one"
            )
        from ..io.atomic import check_output_dir
        from ..io.dirlock import locked_run

        if Path(args.run_dir).is_dir():  # (a missing run is reported by replay_from_run)
            check_output_dir(out.parent)  # exit 2 before the replay is built
        inside = Path(os.path.abspath(out)).parent == Path(os.path.abspath(args.run_dir))
        with locked_run(args.run_dir, writes_into=inside):  # not while a 'fleet run --force' rewrites it
            info = replay_from_run(args.run_dir, out, max_bytes=int(args.max_mb * 1e6))
        from ..viewer.replay import shrink_note

        note = shrink_note(info)
        print(f"{out} ({info['frames']} frames, {info['bytes'] / 1e6:.1f} MB)" + (f"; {note}" if note else ""))
        return 0
    if cmd == "bench":
        from ..bench.command import bench_command

        return bench_command(args)
    if cmd == "sweep":
        from ..sweep import sweep_command
        from .outdir import refuse_nested

        refuse_nested(Path(args.out))  # a sweep inside a run (or another sweep) would be deleted by its --force

        return sweep_command(args)
    raise FleetError(f"unknown command {cmd!r}")  # pragma: no cover - argparse rejects it first


def _robots() -> int:
    from ..robot.listing import listing_lines

    print("\n".join(listing_lines()))
    return 0


def _check(args) -> int:
    from ..io.build import build_system
    from ..io.scenario import load_scenario

    sc = load_scenario(args.scenario, args.overrides)
    system, extra = build_system(sc)
    _report_meshes(args.scenario, system)
    kinds = sorted({a.observer.kind for a in system.agents})
    print(
        f"{args.scenario}: ok: {system.N} agents ({', '.join(sorted({a.robot.name for a in system.agents}))}), "
        f"{sc.cfg.formation.space} space, {len(system.edges)} edges, observer {'/'.join(kinds)}, "
        f"{sc.cfg.simulation.duration:g} s at dt = {sc.cfg.simulation.dt:g} s ({sc.cfg.simulation.integrator})"
    )
    if extra.get("bodies") is not None:  # body avoidance: what stands in for each robot's bodies
        for line in dict.fromkeys(s.description for s in extra["bodies"].sets):
            print(f"  bodies: {line}")
    if extra.get("cell") is not None:  # obstacles, self-collision, joint limits: the pairs that take part
        from ..bodies.cell_config import describe_cell

        for line in describe_cell(extra["cell"]):
            print(f"  cell: {line}")
    if system.path is not None:
        p = system.path
        print(f"  target: moves through {len(p.times)} waypoints ({p.interpolation}) from t = {p.times[0]:g} "
              f"to {p.end_time:g} s, feedforward {'on' if system.feedforward else 'off'}")
    if sc.cfg.simulation.engine != "pinocchio":
        rate = sc.cfg.simulation.control_rate or 1.0 / sc.cfg.simulation.dt
        print(f"  engine: {sc.cfg.simulation.engine} integrates the plant; the controller ticks at {rate:g} Hz")
    from ..io.guarantees import sampled_lines, sampled_theory

    for line in sampled_lines({"sampled": sampled_theory(sc, system, extra["observers"])}):
        print("  " + line.strip())
    from ..io.sensing_config import latency_summary

    line = latency_summary(sc, system.agents, system.gains.b)
    if line is not None:  # sampled runs: the [sensing] chain and what the latency guard found
        print(f"  sensing: {line}")
    return 0


def _report_meshes(scenario: str, system) -> None:
    """One warning line per visual mesh that the viewer and replays will draw as a sphere."""
    from ..robot.meshes import mesh_problems

    seen: dict[str, list[str]] = {}
    for k, a in enumerate(system.agents):
        urdf = str(a.robot.source.urdf)
        if urdf not in seen:
            # a user's URDF (by path) has its meshes test-loaded; installed robots' are trusted
            seen[urdf] = mesh_problems(urdf, check_loading=a.robot.source.origin == "file")
            for p in seen[urdf]:
                print(f"fleet: warning: {scenario}: agents[{k}].robot: {urdf}: {p}; "
                      "--replay and --view draw a sphere instead", file=sys.stderr)
