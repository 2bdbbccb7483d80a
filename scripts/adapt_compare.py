"""Issue 12's adaptation figure: labelled states and training time to reach the scratch model's accuracy,
a run adapted from another model against the same layout trained from scratch (docs/adapt.md).

Reads two layout artifact folders (train/<s>/checkpoint.pt: the curves; eval/*.json: the test accuracy;
logs/train-*.mcap: the states trained on) and prints one markdown table. "Reach" is the first epoch whose
held-out accuracy is at least the scratch run's final held-out accuracy; its time is the training
seconds up to and including that epoch.
Run: python scripts/adapt_compare.py SCRATCH_ARTIFACTS/<layout> ADAPTED_ARTIFACTS/<layout> [SCENARIO]
"""
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import torch  # noqa: E402

from pipeline.audit import read_log  # noqa: E402


def run_of(out: Path, scenario: str) -> dict:
    h = torch.load(out / "train" / scenario / "checkpoint.pt", weights_only=False, map_location="cpu")["history"]
    log = read_log(sorted((out / "logs").glob("train-*.mcap"))[-1])
    states = log["messages"]["/metrics"][-1]["metrics"][scenario].get("states")
    if states is None:               # a log from before train recorded it: the whole set, or adapt_states of it
        from pipeline.artifacts import load_states
        states = len(load_states(out / "scenarios" / f"{scenario}-train.npz"))
        adapt = [m["metrics"] for m in log["messages"].get("/train/adapt", []) if m["metrics"]["scenario"] == scenario]
        if adapt and adapt[-1].get("started_from") and adapt[-1].get("layout_changed"):
            states = min(states, log["messages"]["/run"][0]["config"]["train"]["adapt_states"] or states)
    tests = {p.stem: json.loads(p.read_text())["accuracy_pending"] for p in sorted((out / "eval").glob("*.json"))}
    return {"history": h, "states": states, "tests": tests}


def main(scratch: Path, adapted: Path, scenario: str = "s2") -> int:
    s, a = run_of(scratch, scenario), run_of(adapted, scenario)
    target = s["history"]["holdout_acc"][-1]
    rows = []
    for name, r in (("scratch", s), ("adapted", a)):
        h = r["history"]
        reach = next((i for i, v in enumerate(h["holdout_acc"]) if v >= target), None)
        secs = sum(h["seconds"][:reach + 1]) if reach is not None else None
        rows.append((name, r["states"], len(h["epoch"]), h["holdout_acc"][-1], reach, secs, sum(h["seconds"]),
                     r["tests"]))
    print(f"target: the scratch run's final held-out accuracy {target:.4f} ({scenario})\n")
    print("| run | labelled training states | epochs | final held-out | reached target at epoch | "
          "training s to reach | training s in all | test accuracy (pending) |")
    print("|---|---|---|---|---|---|---|---|")
    for name, n, ep, last, reach, secs, total, tests in rows:
        shown = ", ".join(f"{k} {v:.2%}" for k, v in tests.items())
        print(f"| {name} | {n:,} | {ep} | {last:.4f} | {'-' if reach is None else reach + 1} | "
              f"{'not reached' if secs is None else f'{secs:.0f}'} | {total:.0f} | {shown} |")
    print("\nheld-out accuracy by epoch:")
    for name, r in (("scratch", s), ("adapted", a)):
        print(f"- {name}: " + ", ".join(f"{v:.4f}" for v in r["history"]["holdout_acc"]))
    return 0


if __name__ == "__main__":
    sys.exit(main(Path(sys.argv[1]), Path(sys.argv[2]), *sys.argv[3:4]))
