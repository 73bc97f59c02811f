"""Print the table of a ``fleet bench --json FILE`` report as Markdown (for docs/benchmarks.md).

    .venv/bin/python benchmarks/to_markdown.py runs/bench.json
"""

from __future__ import annotations

import json
import sys


def main(path: str) -> None:
    report = json.load(open(path))
    m = report["machine"]
    print(f"Machine: {m['cpu']}, {m['nproc']} CPUs (`nproc`), Python {m['python']}, "
          f"numpy {m['numpy']}, Pinocchio {m['pinocchio']}, numba {m.get('numba', '?')}; load average at the end "
          f"{', '.join(f'{x:.2f}' for x in m.get('load_average', []))}.\n")
    print("| case | N | sim [s] | steps | wall [s] | CPU [s] | RTF | µs per agent-step "
          "| floor [s] | overhead ratio | CPU ratio |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r in report["cases"]:
        print(f"| {r['name']} | {r['agents']} | {r['sim_time_s']:g} | {r['steps']} | {r['wall_time_s']:.3f} "
              f"| {r['cpu_time_s']:.3f} | {r['real_time_factor']:.2f} | {r['us_per_agent_step']:.2f} "
              f"| {r['floor_s']:.3f} | {r['overhead_ratio']:.2f} | {r['cpu_overhead_ratio']:.2f} |")
    ticks = report.get("controller_ticks") or []
    if ticks and "tick_p99_us" in ticks[0]:
        print("\n| tick case | agents | ticks | median [µs] | p99 [µs] | max [µs] | p99 / median | CPU [µs] "
              "| floor median [µs] | median / floor | floor p99 / median |")
        print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
        for r in ticks:
            print(f"| {r['name']} | {r['agents']} | {r['ticks']} | {r['tick_us']:.1f} | {r['tick_p99_us']:.1f} "
                  f"| {r['tick_max_us']:.0f} | {r['p99_over_median']:.2f} | {r['tick_cpu_us']:.1f} "
                  f"| {r['floor_median_us']:.1f} | {r['overhead_ratio']:.2f} | {r['floor_p99_over_median']:.2f} |")
    targets = report["targets"]
    if len(sys.argv) > 2 and sys.argv[2] == "--retarget":  # the targets of the checked-out fleet.bench
        from fleet.bench.simulation import check_targets
        from fleet.bench.ticks import check_tick_targets

        body = [t for t in targets if "body avoidance" in t["target"]]
        targets = check_targets(report["cases"], report["quick"]) + check_tick_targets(ticks) + body
    if targets:
        print("\n| target | measured | met |")
        print("|---|---:|---|")
        for t in targets:
            extra = f" (CPU {t['cpu_s']:.3g} s)" if "cpu_s" in t else (
                f" (CPU ratio {t['cpu_ratio']:.2f})" if "cpu_ratio" in t else "")
            print(f"| {t['target']} | {t['value']:.3g}{extra} | {'yes' if t['met'] else '**no**'} |")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "runs/bench.json")
