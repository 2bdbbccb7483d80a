"""The row of one dispatch decision on a state with attributes (docs/attributes.md), against the same decision
on the state without them, in the same run.

attribute_decisions: on each floor (floor_layouts), median ms of one decision on dispatch's path (the model
  through ONNX Runtime, one core) on 64 sampled states of 5 pending tasks: without attributes; with every
  attribute given at its default (the hierarchy's keys computed, the network always deciding: the overhead
  alone); with attributes drawn as settings.mix draws them (a charge or a lone task left needs no network).
  Beside them the rule (oracle) the same three ways, and a network of the same shape with the attribute head
  (train.attributes: it reads the tasks' features and decides every state itself) on the drawn states. The
  issue's goal: at most 1.2x today's. The row checks first that the 64 states decide the same with default
  attributes as without, by the model and by the rule.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from ...core.attributes import Attributes, Hierarchy, draw_attributes, with_chargers
from ...core.oracle import aisle_counts
from ...core.policy import ModelPolicy, Requests, choose
from ...core.states import frame_of, sample_states
from .common import SEED, Bench, floor_layouts, layout_config, medians_ms, show

PENDING = 5


def attribute_decisions(b: Bench, figures: dict) -> dict:
    import torch
    from ...core.learn import build_net
    from ...core.segmentation import segment
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    out = {}
    try:
        for name, grid, settings in floor_layouts(b):
            grid = with_chargers(grid, Hierarchy(grid, settings))
            frame = frame_of(grid)
            cfg = dataclasses.replace(layout_config(grid, settings, frame), attributes=False)
            regions = segment(grid, settings.max_aisle_width).regions
            net = build_net(grid, regions, frame, cfg).eval()
            reading = build_net(grid, regions, frame, dataclasses.replace(cfg, attributes=cfg.preset != "paper")).eval()
            out[name] = timings(b, grid, settings, ModelPolicy({PENDING: net}, frame),
                                ModelPolicy({PENDING: reading}, frame))
            r = out[name]
            show(f"attributes {name[:14]}, P={PENDING}", f"{r['drawn_ms']:.2f} ms",
                 f"without {r['plain_ms']:.2f} ms", r["drawn_ms"] / r["plain_ms"],
                 f"defaults {r['defaults_ms']:.2f} ms (x{r['defaults_ms'] / r['plain_ms']:.2f}); reading the attributes "
                 f"{r['reading_drawn_ms']:.2f} ms (x{r['reading_drawn_ms'] / r['plain_ms']:.2f}); rule "
                 f"{r['rule_plain_ms']:.3f} / {r['rule_defaults_ms']:.3f} / {r['rule_drawn_ms']:.3f} ms; goal <= 1.2x")
    finally:
        torch.set_num_threads(threads)
    return out


def timings(b: Bench, grid, settings, policy: ModelPolicy, reading: ModelPolicy) -> dict:
    """Median ms of one decision by the model and by the rule, without, with default and with drawn attributes,
    and by the network that reads them (`reading`) with drawn attributes."""
    sc = type(b.scenario)(f"p{PENDING}", 4, PENDING, 1, 1)
    rng = np.random.default_rng(SEED)
    v, pend, d = sample_states(grid, sc, 64, rng)
    counts = aisle_counts(grid.task_aisle, d, len(grid.aisle_names))
    drawn = draw_attributes(rng, 64, PENDING, settings.mix, len(grid.dock_ids))
    plain = Attributes.plain(64, PENDING)
    rule = Hierarchy(grid, settings)
    ways = {"plain": None, "defaults": plain, "drawn": drawn}

    def once(attrs, decide, i=[0]):
        i[0] = (i[0] + 1) % 64
        j = slice(i[0], i[0] + 1)
        a = None if attrs is None else dataclasses.replace(attrs, priority=attrs.priority[j], due_s=attrs.due_s[j],
                                                           dock=attrs.dock[j], battery=attrs.battery[j])
        return decide(Requests(v[j], pend[j], np.array([PENDING]), counts[j], [list(d[i[0]])], a))

    fns = {}
    for k, attrs in ways.items():
        fns[f"{k}_ms"] = lambda attrs=attrs: once(attrs, lambda req: policy.choose(grid, req, rule))
        fns[f"rule_{k}_ms"] = lambda attrs=attrs: once(attrs, lambda req: choose(grid, req, "oracle", rule=rule))
    fns["reading_drawn_ms"] = lambda: once(drawn, lambda req: reading.choose(grid, req, rule))
    rule.warm()                                          # as the service builds them when it starts
    whole = Requests(v, pend, np.full(64, PENDING), counts, d.tolist())
    with_defaults = dataclasses.replace(whole, attrs=plain)
    for decide in (lambda req: policy.choose(grid, req, rule), lambda req: choose(grid, req, "oracle", rule=rule)):
        assert (decide(with_defaults) == decide(whole)).all(), "default attributes changed a decision"
    return medians_ms(fns, 5 if b.quick else 300)
