"""Command line: `python -m pipeline <command> ...`. Bad input exits 2 with one line, no traceback. A flag
that sets a setting shows that field's docstring and default (pipeline/config/settings.py, docs/configuration.md)
and overrides the layout's layout.yaml; COMMANDS below is the table, one entry per command."""
from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from .config import LayoutError, load_settings
from .config.flags import Arg, arg, counts, on_off, orientation, overrides, setting


# ---------------------------------------------------------------- the arguments only the command line has

def layout_(help_: str | None = None) -> Arg:
    return arg("layout", type=Path, help=help_)


def either_layout(help_: str) -> tuple[Arg, Arg]:
    """LAYOUT positionally, as every stage takes it, with `--layout LAYOUT` kept as an alias."""
    return (arg("layout", type=Path, nargs="?", help=help_),
            arg("--layout", dest="layout_flag", type=Path, metavar="LAYOUT", help="the same, as an option"))


STRICT = arg("--strict", action="store_true", help="exit 1 when the promoted model is kept (default: 0, a normal "
             "outcome; a new model below a bar of its own exits 1 either way)")


RAY = arg("--ray", default="auto", metavar="auto|off|ADDRESS", help="auto: a local Ray with this machine's cores "
          "when there are two tasks or more; off: in this process, one after the other; ADDRESS: join that "
          "cluster (`ray start --head` prints it); docs/cluster.md")


RAY_LABELS = arg("--ray", default="off", metavar="off|auto|ADDRESS", help="where the floors' states are labelled: "
                 "off (default), in this process; auto, a local Ray with this machine's cores, an epoch ahead of "
                 "the training; ADDRESS, that cluster's workers; docs/cluster.md")


class SynthFlags:
    """synth's flags (pipeline.synth.add_flags: one per Warehouse field with a docstring)."""

    def add_to(self, sp: argparse.ArgumentParser) -> None:
        from .synth import add_flags
        add_flags(sp)


# ---------------------------------------------------------------- what each command does

def _config_doc(args) -> int:
    from .core.reference import reference_markdown
    text = reference_markdown()
    if args.check:
        same = args.out.is_file() and args.out.read_text() == text
        if not same:
            print(f"{args.out}: differs from pipeline/config/settings.py's fields; expected the output of "
                  f"`python -m pipeline config-doc`", file=sys.stderr)
        return 0 if same else 1
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text)
    print(f"config-doc: {args.out}")
    return 0


def _ingest(args):
    from .stages import ingest
    ingest.run(args.layout, args.artifacts)


def _segment(args):
    from .stages import segment
    segment.run(args.layout, args.artifacts)


def _pretrain(args):
    from .stages import pretrain
    pretrain.run(args.out, overrides(args), args.heldout_layout, ray=args.ray)


def _propose(args):
    from .stages import propose
    propose.run(args.layout, args.artifacts, overrides(args), write=args.write)


def _layout(args):
    from . import onboard
    return onboard.run(args.layout, args.artifacts, strict=args.strict, source=args.source)


def _layouts(args):
    from . import onboard
    return onboard.run_many(args.layouts, args.artifacts, args.ray)


def _train(args):
    from .stages import train
    train.run(args.layout, args.artifacts, init_from=args.init_from)


def _evaluate(args):
    from .stages import evaluate
    evaluate.run(args.layout, args.artifacts)


def _gate(args):
    from .onboard import outcome
    from .stages import gate
    status, what = outcome(gate.run(args.layout, args.artifacts), args.strict)
    print(f"gate {args.layout}: {what}")
    return status


def _coverage(args):
    from .stages import coverage
    coverage.run(args.layout, args.artifacts, args.model, overrides(args))


def _retrain(args):
    from .stages import retrain
    retrain.run(args.layout, args.artifacts, args.logs, overrides(args))


def _promote(args):
    from .artifacts import paths
    from .artifacts.promotion import read_card, rollback
    if not args.rollback:
        raise LayoutError("promote: expected --rollback; a new model is promoted by "
                          f"`python -m pipeline gate {args.layout}` when it clears every bar")
    final = rollback(paths.artifacts_of(args.layout, args.artifacts))
    card = read_card(final)
    print(f"promote --rollback: {final} holds the model created {card.get('created', '?')} again; "
          f"the one it replaced is in {paths.prev_dir(final.parent)}")


def _validate(args):
    from .stages import validate
    return validate.run(args.artifacts, overrides(args).get("validate", {}).get("states"))


def _scenarios(args):
    from .stages import scenarios
    scenarios.run(args.layout, args.artifacts, overrides(args))


def _dispatch(args):
    from .serve import dispatch
    dispatch.run(args.layout, args.policy, args.states, args.artifacts, args.model)


def _serve(args):
    from .serve import app
    s = load_settings(args.layout, overrides(args)).serve
    app.run(args.layout, args.artifacts, s.host, s.port, args.log_dir, s.rotate_decisions, s.rotate_seconds,
            s.check_seconds, s.max_body_bytes, s.read_timeout_seconds)


def _simulate(args):
    from .sim import run as sim
    many = overrides(args, leave=("seed",))             # seeds 0..seeds-1: --seed is one shift's
    if args.compare:
        sim.compare(args.layout, args.artifacts, many, ray=args.ray)
    if args.sweep:
        sim.sweep(args.layout, args.artifacts, many, ray=args.ray)
    if not (args.compare or args.sweep):
        sim.run(args.layout, args.artifacts, args.policy, overrides(args, leave=("simulate.seeds",)))


def _inspect(args):
    from .audit.inspect import inspect_main, recover_main
    if (args.recover is None) == (args.log is None):
        raise LayoutError("inspect: expected either FILE.mcap or --recover IN OUT")
    if args.recover is not None:
        return recover_main(*args.recover)
    grid = settings = None
    if args.layout is not None:                  # read-only: the layout's grid, built in memory if need be
        from .artifacts.npz import layout_grid
        settings = load_settings(args.layout)
        grid = layout_grid(args.layout, args.artifacts, settings)
    return inspect_main(args.log, grid, settings)


def _synth(args):
    from . import synth
    flags = {name: getattr(args, name) for name in synth.flag_help()} | {"origin": args.origin}
    print(synth.write(args.out, synth.from_flags(args.preset, flags), force=args.force))


def _bench(args):
    from .tools import bench
    if args.serve:
        bench.serving(seconds=args.seconds, rate=args.rate, clients=args.clients)
    else:
        bench.main(quick=args.quick, scale=tuple(c for c in args.scale.split(",") if c and c != "none"),
                   rows=tuple(r for r in args.rows.split(",") if r), aoti=args.aoti)


# ---------------------------------------------------------------- the table

@dataclass(frozen=True)
class Command:
    name: str
    help: str
    args: tuple
    call: Callable[[argparse.Namespace], int | None]
    description: str | None = None


COMMANDS = (
    Command("ingest", "map + tasks -> planning grid, pick cells, path distances",
            (layout_("layout folder (map.yaml, tasks.yaml, optional layout.yaml)"),), _ingest),
    Command("segment", "aisle regions from the map, checked against the annotation",
            (layout_("layout folder (map.yaml, tasks.yaml, optional layout.yaml)"),), _segment),
    Command("propose", "propose tasks.yaml from map.yaml alone: racks, faces, aisles, slots, for you to confirm", (
        layout_("layout folder with a map.yaml (a tasks.yaml there is never touched)"),
        arg("--write", type=Path, metavar="OUT", help="write a new layout folder OUT (map.yaml, the proposal as "
            "tasks.yaml, layout.yaml) instead of LAYOUT/tasks.proposed.yaml"),
        setting("--pitch", "propose.slot_pitch", type=float, metavar="M"),
        setting("--standoff", "propose.standoff", type=float, metavar="M"),
        setting("--end-margin", "propose.end_margin", type=float, metavar="M"),
        setting("--rack-depth", "propose.rack_depth", type=float, nargs=2, metavar=("MIN", "MAX")),
        setting("--min-aisle-width", "propose.min_aisle_width", type=float, metavar="M"),
        setting("--max-aisle-width", "propose.max_aisle_width", type=float, metavar="M"),
        setting("--roi", "propose.roi", type=float, nargs=4, metavar=("X_MIN", "Y_MIN", "X_MAX", "Y_MAX")),
        setting("--orientation", "propose.orientation", type=orientation, metavar="DEG")), _propose,
        "Writes LAYOUT/tasks.proposed.yaml (or, with --write OUT, a new layout folder) and "
        "ARTIFACTS/<name>/propose/{preview.png, report.md}; a map it cannot read as racks gets one message and no file."),
    Command("pretrain", "one floor-preset model pretrained on many synthetic floors, scored on floors it never saw", (
        arg("out", type=Path, help="folder for the floors, the checkpoint, model.pt, card.json and report.md "
            "(OUT/layout.yaml, optional: sections pretrain and train)"),
        arg("--heldout-layout", type=Path, nargs="*", default=[], metavar="DIR",
            help="real layout folders to score zero-shot every epoch (never trained on)"),
        setting("--floors", "pretrain.floors", type=int, metavar="N"),
        setting("--heldout", "pretrain.heldout", type=int, metavar="N"),
        setting("--epochs", "pretrain.epochs", type=int, metavar="N"),
        setting("--states", "pretrain.states", type=int, metavar="N"),
        setting("--head-epochs", "pretrain.head_epochs", type=int, metavar="N"),
        setting("--path-distance", "train.path_distance", type=on_off, metavar="on|off"), RAY_LABELS), _pretrain,
        "A killed run resumes from OUT/checkpoint.pt; the floors are drawn once into OUT/floors/."),
    Command("layout", "every stage, ingest to promoted model and report, skipping what is up to date", (
        layout_(),
        arg("--from", dest="source", metavar="X", help="start training from X's promoted model (a layout name or "
            "folder, a promoted folder, or a pretrain OUT folder): what still fits is kept, the rest re-initialised "
            "(docs/adapt.md, docs/pretrain.md)"),
        STRICT), _layout),
    Command("layouts", "`layout` for every folder given, each a task on Ray (or in turn), then one table", (
        arg("layouts", type=Path, nargs="+", help="layout folders"), RAY), _layouts),
    Command("train", "train one model per scenario (resumes a killed run)", (
        layout_(), arg("--init-from", type=Path, help="promoted model folder, or a pretrain OUT folder, to fine-tune from")), _train),
    Command("evaluate", "accuracy and TISA of the trained models on fresh states", (layout_(),), _evaluate),
    Command("gate", "promote the trained models if they clear every bar", (layout_(), STRICT), _gate),
    Command("coverage", "accuracy and TISA by pending count x fleet size -> report/coverage.{md,png}", (
        layout_(),
        arg("--model", type=Path, help="promoted folder or model.pt file (default: the layout's promoted model)"),
        setting("--states", "coverage.states", type=int),
        setting("--pending", "coverage.pending", type=counts),
        setting("--fleets", "coverage.fleets", type=counts)), _coverage),
    Command("retrain", "DAgger: label the promoted model's least confident states (decision logs or roll-outs) "
            "with the oracle, fine-tune, gate, promote", (
        layout_(),
        arg("--logs", type=Path, nargs="+", metavar="FILE_OR_DIR",
            help="decision logs (.mcap with /decisions) or folders of them (default: roll the model out)"),
        setting("--rounds", "retrain.rounds", type=int),
        setting("--select", "retrain.select", choices=("confidence", "random")),
        setting("--budget", "retrain.budget", type=int)), _retrain),
    Command("promote", "promoted model registry: --rollback restores promoted.prev/ as promoted/", (
        layout_("layout folder (its models in ARTIFACTS/<name>/promoted)"),
        arg("--rollback", action="store_true", help="swap promoted.prev/ and promoted/ back (renames only, after "
            "the SHA-256 check of the restored weights; a second rollback undoes the first)")), _promote),
    Command("validate", "re-check every promoted model in ARTIFACTS/*/promoted",
            (setting("--states", "validate.states", type=int),), _validate),
    Command("scenarios", "seeded labelled dispatch states for each scenario", (
        layout_(),
        setting("--vehicles", "scenarios[i].vehicles", type=int),
        setting("--pending", "scenarios[i].pending", type=int),
        setting("--train", "scenarios[i].train", type=int),
        setting("--test", "scenarios[i].test", type=int),
        setting("--seed", "seed", type=int)), _scenarios,
        "Without --vehicles or --pending, --train and --test resize every scenario of the layout; with "
        "either, one scenario named v<V>p<P> (the count not given from the layout's first scenario)."),
    Command("dispatch", "choose a task for each state of a JSONL file", (
        *either_layout("layout folder (ingested; its model in ARTIFACTS/<name>/promoted)"),
        arg("--policy", required=True, help="oracle, std or model"),
        arg("--states", type=Path, required=True, help="JSONL, one state per line"),
        arg("--model", type=Path, help="model folder (default: the layout's promoted model)")), _dispatch),
    Command("serve", "the promoted model over HTTP: POST /v1/dispatch, GET /v1/health, /v1/model", (
        *either_layout("layout folder (its model in ARTIFACTS/<name>/promoted)"),
        setting("--host", "serve.host"),
        setting("--port", "serve.port", type=int),
        arg("--log-dir", type=Path, help="decision logs (default: ARTIFACTS/<name>/logs)"),
        setting("--rotate-decisions", "serve.rotate_decisions", type=int, metavar="N"),
        setting("--rotate-seconds", "serve.rotate_seconds", type=float, metavar="M"),
        setting("--check-seconds", "serve.check_seconds", type=float, metavar="S"),
        setting("--max-body-bytes", "serve.max_body_bytes", type=int, metavar="B"),
        setting("--read-timeout-seconds", "serve.read_timeout_seconds", type=float, metavar="T")), _serve),
    Command("simulate", "closed-loop fleet simulation of a shift; --compare / --sweep policies", (
        *either_layout("layout folder (ingested and segmented)"),
        arg("--policy", default="oracle", help="std, oracle, opentcs, model or random (default: %(default)s)"),
        setting("--vehicles", "simulate.vehicles", type=int),
        setting("--hours", "simulate.hours", type=float),
        setting("--rate", "simulate.task_rate_per_hour", type=float),
        setting("--seed", "seed", "the seed of one run", type=int),
        setting("--traffic-rule", "simulate.traffic_rule"),
        setting("--scene-seconds", "simulate.scene_seconds", type=float),
        setting("--priority-share", "simulate.priority_share", type=float),
        setting("--urgent-share", "simulate.urgent_share", type=float),
        setting("--battery", "simulate.battery", type=on_off, metavar="on|off"),
        setting("--charge-resume", "simulate.charge_resume", type=float, metavar="SOC"),
        arg("--compare", action="store_true", help="every policy over seeds -> sim/compare.md, compare.png"),
        arg("--sweep", action="store_true", help="std vs oracle over task rates x fleet sizes -> sim/sweep.md"),
        setting("--seeds", "simulate.seeds", type=int), RAY), _simulate),
    Command("inspect", "print what an MCAP audit log holds (an unfinished one too)", (
        arg("log", type=Path, nargs="?"),
        arg("--layout", type=Path, help="layout folder: recompute the oracle on the logged decisions and print "
            "the agreement"),
        arg("--recover", type=Path, nargs=2, metavar=("IN", "OUT"), help="write a finished, indexed copy of an "
            "unfinished log IN (a crashed run's) to OUT, a new file")), _inspect),
    Command("synth", "write a synthetic warehouse layout folder (tests, benchmarks)", (
        arg("out", type=Path, help="layout folder to write (refused if it exists and is not empty)"),
        arg("--preset", metavar="NAME", help="start from a preset: tiny (16 slots, ~600 cells, for tests), S "
            "(~60,000 cells, 198 slots, 9 narrow aisles), M (~120,000 cells, 1,000 slots, 20 aisles), L (~200,000 "
            "cells, 4,000 slots, 40 aisles), paper_two_aisle (layouts/paper_two_aisle exactly)"),
        SynthFlags(),
        arg("--origin", type=float, nargs=2, metavar=("X", "Y"), help="map-frame position of the image's "
            "lower-left corner, m (default: the floor starts at 0, 0)"),
        arg("--force", action="store_true", help="replace OUT if it exists and is not empty")), _synth,
        "Write OUT/{map.yaml, map.pgm, tasks.yaml, layout.yaml}: parallel aisles between rack rows, cross-aisles, "
        "an optional open floor, and the artefacts of a SLAM map. Lengths in metres. A flag given with --preset "
        "overrides the preset's value."),
    Command("bench", "speed figures, each against a baseline in the same run", (
        arg("--scale", default="S", help="synthetic size classes in the floor rows, comma-separated (tiny, S, M, "
            "L; 'none'); default %(default)s (M and L take minutes and GBs to ingest)"),
        arg("--quick", action="store_true", help="smaller sizes (for a smoke test)"),
        arg("--rows", default="", help="only these rows, comma-separated (labelling, rendering, ingest, "
            "paper_datasets, decisions, attribute_decisions, inference, pretrained_start, training, busy_training, stage_memory, simulation, fleet_decision, proposal, "
            "layouts_fanout, compare_fanout); "
            "default all"),
        arg("--aoti", action="store_true", help="the inference rows add torch.export + AOTInductor (a minute of C++)"),
        arg("--serve", action="store_true", help="only the load test of the HTTP service (serve)"),
        arg("--seconds", type=float, default=60.0, help="--serve: steady load duration, s (default %(default)s)"),
        arg("--rate", type=float, default=200.0, help="--serve: requests per second (default %(default)s)"),
        arg("--clients", type=int, default=8, help="--serve: concurrent client threads (default %(default)s)")),
        _bench),
    Command("config-doc", "write the configuration reference generated from the settings", (
        arg("--out", type=Path, default=Path("docs/configuration.md"), help="(default: %(default)s)"),
        arg("--check", action="store_true", help="only compare: exit 1 if the file differs")), _config_doc),
)


def parser() -> argparse.ArgumentParser:
    """COMMANDS as argparse subcommands: each one's arguments added in the table's order."""
    p = argparse.ArgumentParser(prog="python -m pipeline", description=__doc__)
    p.add_argument("--artifacts", type=Path, default=Path("artifacts"),
                   help="root of the per-layout output folders (default: %(default)s)")
    sub = p.add_subparsers(dest="command", required=True)
    for c in COMMANDS:
        sp = sub.add_parser(c.name, help=c.help, description=c.description or c.help)
        for a in c.args:
            a.add_to(sp)
        sp.set_defaults(entry=c)
    return p


def main(argv: list[str] | None = None) -> int:
    p = parser()
    args = p.parse_args(argv)
    if hasattr(args, "layout_flag"):                   # dispatch, serve, simulate: LAYOUT or --layout LAYOUT
        if args.layout is not None and args.layout_flag is not None and args.layout != args.layout_flag:
            p.error(f"{args.command}: two layout folders, {args.layout} and --layout {args.layout_flag}; expected one")
        args.layout = args.layout if args.layout is not None else args.layout_flag
        if args.layout is None:
            p.error(f"{args.command}: the layout folder is missing; expected `{args.command} LAYOUT` (or --layout LAYOUT)")
    try:
        status = args.entry.call(args)
    except LayoutError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:              # a read-only artifacts folder, a full disk: one line, no traceback
        print(f"error: {exc.filename or args.artifacts}: {exc.strerror or exc}; expected a writable artifacts "
              f"folder with free space", file=sys.stderr)
        return 2
    return 0 if status is None else status


if __name__ == "__main__":
    sys.exit(main())
