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
    print("| case | N | sim [s] | steps | wall [s] | wall / sim s | RTF | µs per agent-step "
          "| floor [s] | overhead ratio | CPU ratio |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r in report["cases"]:
        print(f"| {r['name']} | {r['agents']} | {r['sim_time_s']:g} | {r['steps']} | {r['wall_time_s']:.3f} "
              f"| {r['wall_per_sim_s']:.3f} | {r['real_time_factor']:.2f} | {r['us_per_agent_step']:.2f} "
              f"| {r['floor_s']:.3f} | {r['overhead_ratio']:.2f} | {r['cpu_overhead_ratio']:.2f} |")
    if report["targets"]:
        print("\n| target | measured | met |")
        print("|---|---:|---|")
        for t in report["targets"]:
            print(f"| {t['target']} | {t['value']:.3g} | {'yes' if t['met'] else '**no**'} |")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "runs/bench.json")
