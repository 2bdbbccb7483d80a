"""Does the compact distance table (uint16 codes, core.distances.DistTable) change any label on a floor?

    python -m experiments.check_dist_table LAYOUT_DIR [--states N]      # from the repository root

The question of issue 11's compact table, answered in docs/results-history.md (0 labels differ on synth L).

Ingests LAYOUT_DIR in memory (the compact table), then builds the float32 table that ingest kept before,
in row blocks over the whole grid (so no full float32 copy is held), gathering only the distances the
drawn states need. Prints, per scenario (the layout's, plus one of 20 pending tasks for more near-ties),
how many oracle and STD labels differ between the two tables; 0 and 0 is what the compact table claims.
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from scipy.sparse.csgraph import dijkstra

from pipeline.config import Scenario, load_settings
from pipeline.core.distances import move_graph
from pipeline.core.grid import AREA, build_layout
from pipeline.core.oracle import oracle_choice, std_choice
from pipeline.core.states import sample_states


class Gathered:
    """Stands in for a (S, cells) table where only [pending, vehicle[:, None]] of one batch is read."""

    def __init__(self, values: np.ndarray, n_slots: int):
        self.values, self.shape = values, (n_slots, 0)

    def __getitem__(self, key):
        return self.values


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("layout", type=Path)
    ap.add_argument("--states", type=int, default=50_000)
    args = ap.parse_args()
    settings = load_settings(args.layout)
    g = build_layout(args.layout, settings)[0]
    graph = move_graph(g.cells == AREA, g.cell_size)
    scenarios = [*settings.scenarios, Scenario(name="p20", vehicles=4, pending=20)]
    draws = [sample_states(g, sc, args.states, np.random.default_rng([11, i])) for i, sc in enumerate(scenarios)]
    ref = [np.empty(p.shape, np.float32) for _, p, _ in draws]          # (N, P) float32 metres, as before
    block = 64
    for lo in range(0, len(g.pick), block):
        rows = dijkstra(graph, directed=False, indices=g.pick[lo:lo + block]).astype(np.float32)  # (B, H*W)
        for (vehicle, pending, _), out in zip(draws, ref):
            hit = (pending >= lo) & (pending < lo + block)
            n_idx = np.nonzero(hit)[0]
            out[hit] = rows[pending[hit] - lo, vehicle[n_idx]]
    n_aisles = len(g.aisle_names)
    print(f"{g.name}: {len(g.task_ids)} slots, table unit {g.dist.unit * 1000:.4f} mm, "
          f"{g.dist.nbytes / 2**20:.1f} MiB (float32 over every cell: {len(g.task_ids) * g.cells.size * 4 / 2**20:.1f} MiB)")
    for sc, (vehicle, pending, dest), r in zip(scenarios, draws, ref):
        full = Gathered(r, len(g.task_ids))
        o_diff = (oracle_choice(g.dist, g.task_aisle, n_aisles, vehicle, pending, dest)
                  != oracle_choice(full, g.task_aisle, n_aisles, vehicle, pending, dest)).sum()
        s_diff = (std_choice(g.dist, vehicle, pending) != std_choice(full, vehicle, pending)).sum()
        print(f"  {sc.name} ({sc.pending} pending, {sc.vehicles} vehicles): {len(vehicle)} states, "
              f"oracle labels differing {o_diff}, STD labels differing {s_diff}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
