"""Issue 12's adaptation figure: labelled states and training time to reach the scratch model's accuracy,
runs adapted from another model against the same layout trained from scratch (docs/adapt.md).

Reads layout artifact folders (train/<s>/checkpoint.pt: the curves; eval/*.json: the test accuracy;
logs/train-*.mcap: the states trained on and the settings) and prints markdown tables. "Reach" is the
first epoch whose held-out accuracy is at least a target; its time is the training seconds up to and
including that epoch. Two targets: (a) the scratch run's final held-out accuracy, (b) the scratch
model's test accuracy on the scenario (read off the held-out curve, which samples the same scenario
with another seed: no per-epoch test evaluation exists).

Labelled states: a run over fixed training states labels them once, so it counts them once. A run on
fresh states (train.fresh, or the floor preset, which always draws anew) labels a new draw every
epoch, so its count up to an epoch is the states per epoch x the epochs.

Run: python scripts/adapt_compare.py SCRATCH_ARTIFACTS/<layout> ADAPTED_ARTIFACTS/<layout> [MORE_ADAPTED ...] [SCENARIO]
"""
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import torch  # noqa: E402

from pipeline.audit import read_log  # noqa: E402


# Held-out levels reported beside the two targets (fractions of the pending-slot decisions).
LEVELS = (0.98, 0.99, 0.995, 0.998)


def run_of(out: Path, scenario: str) -> dict:
    h = torch.load(out / "train" / scenario / "checkpoint.pt", weights_only=False, map_location="cpu")["history"]
    log = read_log(sorted((out / "logs").glob("train-*.mcap"))[-1])
    config = log["messages"]["/run"][0]["config"]["train"]
    states = log["messages"]["/metrics"][-1]["metrics"][scenario].get("states")
    if states is None:               # a log from before train recorded it: the whole set, or adapt_states of it
        from pipeline.artifacts import load_states
        states = len(load_states(out / "scenarios" / f"{scenario}-train.npz"))
        adapt = [m["metrics"] for m in log["messages"].get("/train/adapt", []) if m["metrics"]["scenario"] == scenario]
        if adapt and adapt[-1].get("started_from") and adapt[-1].get("layout_changed"):
            states = min(states, config["adapt_states"] or states)
    model = torch.load(out / "train" / scenario / "model.pt", weights_only=True, map_location="cpu")
    fresh = bool(config.get("fresh")) or model["model_config"]["preset"] == "floor"
    tests = {p.stem: json.loads(p.read_text())["accuracy_pending"] for p in sorted((out / "eval").glob("*.json"))}
    return {"history": h, "states": states, "fresh": fresh, "tests": tests}


def labelled(r: dict, epochs: int) -> int:
    """Labelled states up to and including `epochs` epochs."""
    return r["states"] * epochs if r["fresh"] else r["states"]


def reach(r: dict, target: float):
    """(epoch, cumulative training s, labelled states) at the first epoch at or above target; None if never."""
    h = r["history"]
    i = next((i for i, v in enumerate(h["holdout_acc"]) if v >= target), None)
    return None if i is None else (i + 1, sum(h["seconds"][:i + 1]), labelled(r, i + 1))


def main(scratch: Path, adapted: list[Path], scenario: str = "s2") -> int:
    s = run_of(scratch, scenario)
    runs = [("scratch", s)] + [(f"adapted {p.parent.name}/{p.name}" if len(adapted) > 1 else "adapted", run_of(p, scenario))
                               for p in adapted]
    targets = {"(a) scratch final held-out": s["history"]["holdout_acc"][-1]}
    if scenario in s["tests"]:
        targets["(b) scratch test accuracy"] = s["tests"][scenario]
    for level in LEVELS:               # intermediate levels, below the scratch run's final
        if level < targets["(a) scratch final held-out"]:
            targets[f"level {level}"] = level
    print(f"scenario {scenario}; targets: " + ", ".join(f"{k} {v:.4f}" for k, v in targets.items()) + "\n")
    print("| run | states per epoch | epochs | labelled states in all | final held-out | training s in all | "
          "test accuracy (pending) |")
    print("|---|---|---|---|---|---|---|")
    for name, r in runs:
        h = r["history"]
        shown = ", ".join(f"{k} {v:.2%}" for k, v in r["tests"].items())
        print(f"| {name} | {r['states']:,}{' (fresh)' if r['fresh'] else ''} | {len(h['epoch'])} | "
              f"{labelled(r, len(h['epoch'])):,} | {h['holdout_acc'][-1]:.4f} | {sum(h['seconds']):.0f} | {shown} |")
    for label, target in targets.items():
        base = reach(s, target)
        print(f"\n{label} {target:.4f}: first epoch at or above it (cumulative training s, labelled states; "
              "ratios to scratch)\n")
        for name, r in runs:
            got = reach(r, target)
            if got is None:
                print(f"- {name}: not reached (best {max(r['history']['holdout_acc']):.4f})")
                continue
            ratio = (f"; states {got[2] / base[2]:.3f}, time {got[1] / base[1]:.3f}"
                     if base is not None and r is not s else "")
            print(f"- {name}: epoch {got[0]}, {got[1]:.0f} s, {got[2]:,} states{ratio}")
    print("\nheld-out accuracy by epoch (cumulative training s):")
    for name, r in runs:
        h, total = r["history"], 0.0
        cells = []
        for v, sec in zip(h["holdout_acc"], h["seconds"]):
            total += sec
            cells.append(f"{v:.4f} ({total:.0f})")
        print(f"- {name}: " + ", ".join(cells))
    return 0


if __name__ == "__main__":
    args = sys.argv[1:]
    scenario = args.pop() if len(args) > 2 and not Path(args[-1]).is_dir() else "s2"
    sys.exit(main(Path(args[0]), [Path(a) for a in args[1:]], scenario))
