"""Command line: `python -m pipeline <stage> ...`. Bad input exits 2 with one line, no traceback."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .config import LayoutError


SYNTH_FLAGS = (   # (pipeline.tools.synth.Warehouse field, metavar, type, help; {default} is the field's default)
    ("aisles", "N", int, "parallel aisles, each between two rack rows (required without --preset)"),
    ("aisle_width", "M", float, "free width between two rack faces, m (default {default}; at least 2 x vehicle "
                                "radius + 2 cells + 2 pixels)"),
    ("slots_per_face", "K", int, "pallet slots along each rack face that borders an aisle, over all rack blocks "
                                 "(default {default})"),
    ("slot_pitch", "M", float, "rack face length per slot along the aisle, m (default {default})"),
    ("rack_depth", "M", float, "depth of one pallet row, m; racks between aisles are two deep (default {default})"),
    ("cross_aisles", "C", int, "mid-rack cross-aisles cutting every rack row (default {default}; front and back "
                               "cross-aisles are always there)"),
    ("cross_width", "M", float, "width of every cross-aisle, m (default {default})"),
    ("open_floor", "M", float, "width of an open floor band right of the racks, m (default {default}: none)"),
    ("docks", "N", int, "drop-off points along the front cross-aisle (default {default})"),
    ("resolution", "M", float, "map resolution, m per pixel (default {default})"),
    ("wall", "M", float, "outer wall thickness, m (default {default})"),
    ("unknown_border", "M", float, "unknown space outside the wall, m (default {default})"),
    ("unknown_patches", "N", int, "unknown blobs (0.3-0.9 m) on wide free floor (default {default})"),
    ("speckle", "PER_M2", float, "isolated occupied/unknown pixels per square metre of free floor outside the "
                                 "aisles, 2 m apart at least (default {default})"),
    ("rack_outline", "M", float, "draw racks as an occupied outline this thick around unknown, m (default "
                                 "{default}: solid racks)"),
    ("rack_gaps", "FRACTION", float, "fraction of each rack outline left free, in gaps of 0.1-0.3 m (default "
                                     "{default}; needs --rack-outline)"),
    ("cell_size", "M", float, "planning cell written to layout.yaml, m (default {default})"),
    ("vehicle_radius", "M", float, "vehicle radius written to layout.yaml, m (default {default})"),
    ("seed", "S", int, "seed of the artefacts' placement (default {default}): same flags, same bytes"),
)

def layout_argument(sp, help_: str) -> None:
    """LAYOUT positionally, as every stage takes it, with `--layout LAYOUT` kept as an alias."""
    sp.add_argument("layout", type=Path, nargs="?", help=help_)
    sp.add_argument("--layout", dest="layout_flag", type=Path, metavar="LAYOUT", help="the same, as an option")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m pipeline", description=__doc__)
    p.add_argument("--artifacts", type=Path, default=Path("artifacts"),
                   help="root of the per-layout output folders (default: artifacts)")
    sub = p.add_subparsers(dest="command", required=True)

    for name, help_ in (("ingest", "map + tasks -> planning grid, pick cells, path distances"),
                        ("segment", "aisle regions from the map, checked against the annotation")):
        sp = sub.add_parser(name, help=help_)
        sp.add_argument("layout", type=Path, help="layout folder (map.yaml, tasks.yaml, optional layout.yaml)")

    for name, help_ in (("layout", "every stage, ingest to promoted model and report, skipping what is up to date"),
                        ("train", "train one model per scenario (resumes a killed run)"),
                        ("evaluate", "accuracy and TISA of the trained models on fresh states"),
                        ("gate", "promote the trained models if they clear every bar")):
        sp = sub.add_parser(name, help=help_)
        sp.add_argument("layout", type=Path)
        if name == "train":
            sp.add_argument("--init-from", type=Path, help="promoted model folder to fine-tune from")
        if name == "layout":
            sp.add_argument("--from", dest="source", metavar="X",
                            help="start training from X's promoted model (a layout name or folder, or a promoted "
                                 "folder): what still fits is kept, the rest re-initialised (docs/adapt.md)")
        if name in ("layout", "gate"):
            sp.add_argument("--strict", action="store_true",
                            help="exit 1 when the promoted model is kept (default: 0, a normal outcome; "
                                 "a new model below a bar of its own exits 1 either way)")

    sp = sub.add_parser("coverage", help="accuracy and TISA by pending count x fleet size -> report/coverage.{md,png}")
    sp.add_argument("layout", type=Path)
    sp.add_argument("--model", type=Path, help="promoted folder or model.pt file (default: the layout's promoted model)")
    sp.add_argument("--states", type=int, default=2000, help="fresh states per cell (default 2000)")
    sp.add_argument("--pending", type=_counts, default=None, help="pending counts, comma-separated "
                    "(default 1,2,3,5,10,20,40,70; capped at the free slots)")
    sp.add_argument("--fleets", type=_counts, default=None, help="fleet sizes, comma-separated (default 2,4,6,8)")

    sp = sub.add_parser("retrain", help="DAgger: label the promoted model's least confident states (decision logs or "
                                        "roll-outs) with the oracle, fine-tune, gate, promote")
    sp.add_argument("layout", type=Path)
    sp.add_argument("--logs", type=Path, nargs="+", metavar="FILE_OR_DIR",
                    help="decision logs (.mcap with /decisions) or folders of them (default: roll the model out)")
    sp.add_argument("--rounds", type=int, help="rounds of the loop (default: retrain.rounds)")
    sp.add_argument("--select", choices=("confidence", "random"), help="(default: retrain.select)")
    sp.add_argument("--budget", type=int, help="states labelled per round (default: retrain.budget)")

    sp = sub.add_parser("promote", help="promoted model registry: --rollback restores promoted.prev/ as promoted/")
    sp.add_argument("layout", type=Path, help="layout folder (its models in ARTIFACTS/<name>/promoted)")
    sp.add_argument("--rollback", action="store_true", help="swap promoted.prev/ and promoted/ back (renames only, "
                    "after the SHA-256 check of the restored weights; a second rollback undoes the first)")

    sp = sub.add_parser("validate", help="re-check every promoted model in ARTIFACTS/*/promoted")
    sp.add_argument("--states", type=int, default=5000, help="fresh test states per scenario")

    sp = sub.add_parser("scenarios", help="seeded labelled dispatch states for each scenario")
    sp.add_argument("layout", type=Path)
    sp.add_argument("--vehicles", type=int, help="one scenario with this fleet size (default: layout's scenarios)")
    sp.add_argument("--pending", type=int, help="pending tasks of that scenario")
    sp.add_argument("--train", type=int, help="training states per scenario")
    sp.add_argument("--test", type=int, help="test states per scenario")
    sp.add_argument("--seed", type=int, help="base seed")

    sp = sub.add_parser("dispatch", help="choose a task for each state of a JSONL file")
    layout_argument(sp, "layout folder (ingested; its model in ARTIFACTS/<name>/promoted)")
    sp.add_argument("--policy", required=True, help="oracle, std or model")
    sp.add_argument("--states", type=Path, required=True, help="JSONL, one state per line")
    sp.add_argument("--model", type=Path, help="model folder (default: the layout's promoted model)")

    sp = sub.add_parser("serve", help="the promoted model over HTTP: POST /v1/dispatch, GET /v1/health, /v1/model")
    layout_argument(sp, "layout folder (its model in ARTIFACTS/<name>/promoted)")
    sp.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1: this machine only)")
    sp.add_argument("--port", type=int, default=8000, help="(default 8000)")
    sp.add_argument("--log-dir", type=Path, help="decision logs (default: ARTIFACTS/<name>/logs)")
    sp.add_argument("--rotate-decisions", type=int, default=10_000, metavar="N",
                    help="start a new decision log file every N decisions (default 10000)")
    sp.add_argument("--rotate-seconds", type=float, default=3600.0, metavar="M",
                    help="... or every M seconds (default 3600)")
    sp.add_argument("--check-seconds", type=float, default=1.0, metavar="S",
                    help="look for a newly promoted model at most every S seconds (default 1)")

    sp = sub.add_parser("simulate", help="closed-loop fleet simulation of a shift; --compare / --sweep policies")
    layout_argument(sp, "layout folder (ingested and segmented)")
    sp.add_argument("--policy", default="oracle", help="std, oracle, model or random (default: oracle)")
    sp.add_argument("--vehicles", type=int, help="fleet size (default: settings simulate.vehicles, 4)")
    sp.add_argument("--hours", type=float, help="shift length in simulated hours (default: 8)")
    sp.add_argument("--rate", type=float, help="task arrivals per hour (default: simulate.task_rate_per_hour, 60)")
    sp.add_argument("--seed", type=int, help="seed of one run (default: the layout's seed, 0)")
    sp.add_argument("--traffic-rule", help="slowdown (default), no_passing or none")
    sp.add_argument("--scene-seconds", type=float, help="simulated s between /scene messages (0: none; default 10)")
    sp.add_argument("--compare", action="store_true", help="every policy over seeds -> sim/compare.md, compare.png")
    sp.add_argument("--sweep", action="store_true", help="std vs oracle over task rates x fleet sizes -> sim/sweep.md")
    sp.add_argument("--seeds", type=int, help="seeds per policy / condition for --compare, --sweep (default 10)")

    sp = sub.add_parser("inspect", help="print what an MCAP audit log holds (an unfinished one too)")
    sp.add_argument("log", type=Path, nargs="?")
    sp.add_argument("--layout", type=Path, help="layout folder: recompute the oracle on the logged decisions and "
                                                "print the agreement")
    sp.add_argument("--recover", type=Path, nargs=2, metavar=("IN", "OUT"),
                    help="write a finished, indexed copy of an unfinished log IN (a crashed run's) to OUT, a new file")

    sp = sub.add_parser("synth", help="write a synthetic warehouse layout folder (tests, benchmarks)",
                        description="Write OUT/{map.yaml, map.pgm, tasks.yaml, layout.yaml}: parallel aisles between "
                                    "rack rows, cross-aisles, an optional open floor, and the artefacts of a SLAM map. "
                                    "Lengths in metres. A flag given with --preset overrides the preset's value.")
    sp.add_argument("out", type=Path, help="layout folder to write (refused if it exists and is not empty)")
    sp.add_argument("--preset", metavar="NAME", help="start from a preset: tiny (16 slots, ~600 cells, for tests), S (~60,000 "
                                     "cells, 198 slots, 9 narrow aisles), M (~120,000 cells, 1,000 slots, 20 "
                                     "aisles), L (~200,000 cells, 4,000 slots, 40 aisles), paper_two_aisle "
                                     "(layouts/paper_two_aisle exactly)")
    from .tools.synth import Warehouse
    defaults = Warehouse()
    for name, metavar, kind, text in SYNTH_FLAGS:
        sp.add_argument("--" + name.replace("_", "-"), metavar=metavar, type=kind,
                        help=text.format(default=getattr(defaults, name)))
    sp.add_argument("--origin", type=float, nargs=2, metavar=("X", "Y"),
                    help="map-frame position of the image's lower-left corner, m (default: the floor starts at 0, 0)")
    sp.add_argument("--force", action="store_true", help="replace OUT if it exists and is not empty")

    sp = sub.add_parser("bench", help="speed figures, each against a baseline in the same run")
    sp.add_argument("--scale", default="S", help="synthetic size classes in the floor rows, comma-separated "
                    "(tiny, S, M, L; 'none'); default S (M and L take minutes and GBs to ingest)")
    sp.add_argument("--quick", action="store_true", help="smaller sizes (for a smoke test)")
    sp.add_argument("--rows", default="", help="only these rows, comma-separated (labelling, rendering, ingest, "
                    "paper_datasets, decisions, inference, training, stage_memory, simulation); default all")
    sp.add_argument("--aoti", action="store_true", help="the inference rows add torch.export + AOTInductor (a minute of C++)")
    sp.add_argument("--serve", action="store_true", help="only the load test of the HTTP service (serve)")
    sp.add_argument("--seconds", type=float, default=60.0, help="--serve: steady load duration, s (default 60)")
    sp.add_argument("--rate", type=float, default=200.0, help="--serve: requests per second (default 200)")
    sp.add_argument("--clients", type=int, default=8, help="--serve: concurrent client threads (default 8)")

    sp = sub.add_parser("config-doc", help="write the configuration reference generated from the settings")
    sp.add_argument("--out", type=Path, default=Path("docs/configuration.md"), help="(default: docs/configuration.md)")
    sp.add_argument("--check", action="store_true", help="only compare: exit 1 if the file differs")

    args = p.parse_args(argv)
    if hasattr(args, "layout_flag"):                   # dispatch, serve, simulate: LAYOUT or --layout LAYOUT
        if args.layout is not None and args.layout_flag is not None and args.layout != args.layout_flag:
            p.error(f"{args.command}: two layout folders, {args.layout} and --layout {args.layout_flag}; expected one")
        args.layout = args.layout if args.layout is not None else args.layout_flag
        if args.layout is None:
            p.error(f"{args.command}: the layout folder is missing; expected `{args.command} LAYOUT` (or --layout LAYOUT)")
    try:
        if args.command == "config-doc":
            from .config import reference_markdown
            text = reference_markdown()
            if args.check:
                same = args.out.is_file() and args.out.read_text() == text
                if not same:
                    print(f"{args.out}: differs from pipeline/config.py's fields; expected the output of "
                          f"`python -m pipeline config-doc`", file=sys.stderr)
                return 0 if same else 1
            args.out.parent.mkdir(parents=True, exist_ok=True)
            args.out.write_text(text)
            print(f"config-doc: {args.out}")
            return 0
        if args.command == "ingest":
            from .stages import ingest
            ingest.run(args.layout, args.artifacts)
        elif args.command == "segment":
            from .stages import segment
            segment.run(args.layout, args.artifacts)
        elif args.command == "layout":
            from . import onboard
            return onboard.run(args.layout, args.artifacts, strict=args.strict, source=args.source)
        elif args.command == "train":
            from .stages import train
            train.run(args.layout, args.artifacts, init_from=args.init_from)
        elif args.command == "evaluate":
            from .stages import evaluate
            evaluate.run(args.layout, args.artifacts)
        elif args.command == "gate":
            from .onboard import outcome
            from .stages import gate
            status, what = outcome(gate.run(args.layout, args.artifacts), args.strict)
            print(f"gate {args.layout}: {what}")
            return status
        elif args.command == "coverage":
            from .stages import coverage
            from .core.metrics import COVERAGE_FLEETS, COVERAGE_PENDING
            coverage.run(args.layout, args.artifacts, args.model, args.states, args.pending or COVERAGE_PENDING,
                         args.fleets or COVERAGE_FLEETS)
        elif args.command == "retrain":
            from .stages import retrain
            retrain.run(args.layout, args.artifacts, logs=args.logs, rounds=args.rounds, select=args.select,
                        budget=args.budget)
        elif args.command == "promote":
            from .artifacts import artifacts_of, read_card, rollback
            if not args.rollback:
                raise LayoutError("promote: expected --rollback; a new model is promoted by "
                                  f"`python -m pipeline gate {args.layout}` when it clears every bar")
            final = rollback(artifacts_of(args.layout, args.artifacts))
            card = read_card(final)
            print(f"promote --rollback: {final} holds the model created {card.get('created', '?')} again; "
                  f"the one it replaced is in {final.with_name('promoted.prev')}")
        elif args.command == "validate":
            from .stages import validate
            return validate.run(args.artifacts, args.states)
        elif args.command == "scenarios":
            from .stages import scenarios
            overrides = {"seed": args.seed} if args.seed is not None else {}
            sizes = {k: v for k, v in (("train", args.train), ("test", args.test)) if v is not None}
            if args.vehicles is not None or args.pending is not None or sizes:
                from .config import load_settings
                base = load_settings(args.layout).scenarios
                if args.vehicles is None and args.pending is None:       # the layout's scenarios, resized
                    overrides["scenarios"] = [{"name": s.name, "vehicles": s.vehicles, "pending": s.pending, **sizes}
                                              for s in base]
                else:                                                     # one scenario, named after them
                    v = base[0].vehicles if args.vehicles is None else args.vehicles
                    pnd = base[0].pending if args.pending is None else args.pending
                    overrides["scenarios"] = [{"name": f"v{v}p{pnd}", "vehicles": v, "pending": pnd, **sizes}]
            scenarios.run(args.layout, args.artifacts, overrides)
        elif args.command == "dispatch":
            from .serve import dispatch
            dispatch.run(args.layout, args.policy, args.states, args.artifacts, args.model)
        elif args.command == "serve":
            from .serve import app
            app.run(args.layout, args.artifacts, args.host, args.port, args.log_dir, args.rotate_decisions,
                    args.rotate_seconds, args.check_seconds)
        elif args.command == "simulate":
            from .sim import run as sim
            knobs = {"vehicles": args.vehicles, "hours": args.hours, "task_rate_per_hour": args.rate,
                     "traffic_rule": args.traffic_rule, "scene_seconds": args.scene_seconds}
            if args.compare or args.sweep:
                if args.compare:
                    sim.compare(args.layout, args.artifacts, args.seeds, **knobs)
                if args.sweep:
                    sim.sweep(args.layout, args.artifacts, args.seeds, **knobs)
            else:
                sim.run(args.layout, args.artifacts, args.policy, args.seed, **knobs)
        elif args.command == "inspect":
            from .audit.inspect import inspect_main, recover_main
            if (args.recover is None) == (args.log is None):
                raise LayoutError("inspect: expected either FILE.mcap or --recover IN OUT")
            if args.recover is not None:
                return recover_main(*args.recover)
            grid = reach = None
            if args.layout is not None:                  # read-only: the layout's grid, built in memory if need be
                from .artifacts import layout_grid
                from .config import load_settings
                settings = load_settings(args.layout)
                grid, reach = layout_grid(args.layout, args.artifacts, settings), settings.reach
            return inspect_main(args.log, grid, reach)
        elif args.command == "synth":
            from .tools import synth
            flags = {k: v for k, v in vars(args).items() if k not in ("command", "artifacts", "out", "preset", "force")}
            print(synth.write(args.out, synth.from_flags(args.preset, flags), force=args.force))
        elif args.command == "bench":
            from .tools import bench
            if args.serve:
                bench.serving(seconds=args.seconds, rate=args.rate, clients=args.clients)
            else:
                bench.main(quick=args.quick, scale=tuple(c for c in args.scale.split(",") if c and c != "none"),
                           rows=tuple(r for r in args.rows.split(",") if r), aoti=args.aoti)
    except LayoutError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:              # a read-only artifacts folder, a full disk: one line, no traceback
        print(f"error: {exc.filename or args.artifacts}: {exc.strerror or exc}; expected a writable artifacts "
              f"folder with free space", file=sys.stderr)
        return 2
    return 0


def _counts(text: str) -> tuple[int, ...]:
    """'1,2,3' -> (1, 2, 3): positive integers, for argparse (which prints the message and exits 2)."""
    try:
        out = tuple(int(t) for t in text.split(",") if t.strip())
    except ValueError:
        out = ()
    if not out or min(out) < 1:
        raise argparse.ArgumentTypeError(f"found {text!r}; expected positive integers, comma-separated")
    return out


if __name__ == "__main__":
    sys.exit(main())
