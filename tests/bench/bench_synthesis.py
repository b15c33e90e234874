"""Benchmark: synthesize a ~7,000-node glass pane star (the paper's cracked pane over the Mona
Lisa had 6,776 nodes, 50 placed by hand) and print JSON. Not a unit test: timings are noisy.

    .venv/bin/python tests/bench/bench_synthesis.py
"""

from __future__ import annotations

import json
import statistics
import time

from pipeline.crack.synthesis import synthesize

PANE_RECIPE = {
    "name": "pane",
    "material": "glass",
    "description": "Cracked pane: a coarse star refined by smoothing",
    "seed": 1,
    "generator": "radial_star",
    "parameters": {"radial_count": 16, "ring_count": 5, "ring_spacing": 0.17, "segment_length": 0.08, "jaggedness": 0.2},
    "steps": [{"op": "perturb", "segment_length": 0.06, "jaggedness": 0.1}, {"op": "smooth", "iterations": 4}],
}


def main() -> None:
    runs = []
    template = None
    for _ in range(5):
        started = time.perf_counter()
        template = synthesize(PANE_RECIPE)
        runs.append(time.perf_counter() - started)
    assert template is not None
    print(
        json.dumps(
            {
                "benchmark": "synthesis",
                "nodes": template.pattern.node_count,
                "arcs": template.pattern.arc_count,
                "closing_arcs": sum(a.closing for a in template.pattern.arcs),
                "seconds_median": round(statistics.median(runs), 4),
                "seconds_min": round(min(runs), 4),
                "seconds_max": round(max(runs), 4),
                "runs": len(runs),
            }
        )
    )


if __name__ == "__main__":
    main()
