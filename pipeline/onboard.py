"""`make layout`: a layout folder all the way to a promoted, validated dispatcher, in one command.

ingest -> segment -> scenarios -> train -> evaluate -> gate -> report. Each stage is skipped when
its inputs (files, settings, and the code of the modules it runs) are unchanged since it last
succeeded; the fingerprints live in artifacts/<layout>/stamps.json. "The modules it runs" are the
stage module and every project module it imports (codehash), read from the source. A run reads each
file once, down the layers (begin_run: the settings, map.yaml, the layout's files, the stamps, the
promoted card), and keeps every file's SHA-256 (artifacts.filehashes) until a stage rewrites it.

Adapting instead of starting over: with `--from X` (a layout name, a layout folder or a promoted
folder), training starts from X's promoted model; and when the layout's own promoted card no longer
matches the layout's files (slots added, moved or removed, an aisle closed), it says so and starts
from that model. stages/train.py takes over what still fits (core.transfer) and trains on fewer
states (train.adapt_states, train.fine_tune_epochs), or says why nothing fits and trains from scratch.
"""
from __future__ import annotations

import hashlib
import json
import time
from dataclasses import dataclass, field
from pathlib import Path

from .artifacts import paths
from .artifacts.atomic import write_json
from .artifacts.filehashes import FileHashes
from .artifacts.lock import layout_lock
from .artifacts.npz import load_layout
from .artifacts.paths import artifacts_of
from .artifacts.promotion import read_card, source_layout_ids
from .artifacts.provenance import changed_roles, layout_input_files
from .audit.codehash import code_sha256
from .config import LayoutError, Settings, load_settings
from .core.mapio import parse_map_yaml
from .core.metrics import behind
from .stages import GRAPH, STAGES, Stage

__all__ = ["STAGES", "Run", "outcome", "run", "run_many", "run_one"]   # STAGES: the names in order


@dataclass
class Run:
    """What one `make layout` run has read, each file once: `begin_run` reads the settings, the layout's
    files, the stamps and the promoted card before the first stage, and `files` keeps every file's SHA-256
    for the fingerprints, reading a file again only once a stage has rewritten it."""
    layout_dir: Path
    out: Path                             # artifacts/<layout>/
    settings: Settings
    image: Path                           # the image map.yaml names
    inputs: dict[str, str | None]         # SHA-256 of the layout's input files by role (a card's layout_inputs)
    stamps: dict                          # stamps.json: each stage's fingerprint when it last ran
    files: FileHashes
    parsed: tuple = field(default=(None, None))     # (card.json's bytes, the card read from them)

    def card(self) -> dict | None:
        """The promoted card as it is now (None before the first promotion); read_card's error when it
        cannot be read, where it is first needed."""
        data = self.files.read(paths.promoted_card(self.out))
        if data is not self.parsed[0]:
            self.parsed = (data, None if data is None else read_card(paths.promoted_dir(self.out), data))
        return self.parsed[1]


def begin_run(layout_dir: Path, out: Path) -> Run:
    """Read what a run decides on, down the layers and each file once: the settings (layout.yaml), map.yaml
    (the image it names), the SHA-256 of every input file (the image and tasks.yaml read here), then the
    artifacts: stamps.json and the promoted card (its bytes; parsed where first needed)."""
    files = FileHashes()
    settings = load_settings(layout_dir, data=files.read(layout_dir / "layout.yaml"))
    image = parse_map_yaml(layout_dir / "map.yaml", files.read(layout_dir / "map.yaml")).image
    inputs = {role: files.sha256(path) for role, path in layout_input_files(layout_dir, image).items()}
    stamps = files.read(paths.stamps_json(out))
    files.read(paths.promoted_card(out))
    return Run(layout_dir, out, settings, image, inputs, json.loads(stamps) if stamps is not None else {}, files)


def files_sha256(files, hashes: FileHashes) -> str:
    """One SHA-256 over the files' names and SHA-256s, in order (a missing file as `<missing>`)."""
    h = hashlib.sha256()
    for p in files:
        h.update(Path(p).name.encode())
        h.update((hashes.sha256(p) or "<missing>").encode())
    return h.hexdigest()


def stage_files(names: tuple[str, ...], layout_dir: Path, out: Path, scenarios: list[str] | None = None,
                image: Path | None = None) -> list[Path]:
    """The files a graph entry names (stages.GRAPH's notation): `layout:` ones in the layout folder (`layout:image`
    is map.yaml's image, `image`), the others in out/, a glob expanded in sorted order, `{s}` once per scenario."""
    files = []
    for p in names:
        if p == "layout:image":
            files.append(image)
        elif p.startswith("layout:"):
            files.append(layout_dir / p.removeprefix("layout:"))
        elif "*" in p:
            files += sorted(out.glob(p))
        elif "{s}" in p:
            files += [out / p.format(s=s) for s in scenarios]
        else:
            files.append(out / p)
    return files


def fingerprint(run: Run, st: Stage) -> str:
    """A stage's fingerprint as its inputs are now (later stages read earlier outputs): the SHA-256 of the
    files it reads, the code of the modules it runs (codehash), the settings it reads."""
    s = run.settings.to_dict()
    keyed = s if st.settings == ("*",) else {k: s[k] for k in st.settings}
    return (files_sha256(stage_files(st.reads, run.layout_dir, run.out, image=run.image), run.files)
            + code_sha256(f"pipeline.stages.{st.name}") + json.dumps(keyed, sort_keys=True, default=str))


def stage_outputs(out: Path, scenarios: list[str]) -> dict[str, list[Path]]:
    """What each stage leaves in out/ for the next ones: a stage whose fingerprint is unchanged is skipped
    only while these are all there."""
    return {st.name: stage_files(st.writes, out, out, scenarios) for st in GRAPH}


def outcome(decision: dict, strict: bool = False) -> tuple[int, str]:
    """(exit status, what happened) of a gate decision. Keeping an equally good promoted model (the
    candidate clears every bar of its own and fails only the comparison with the promoted model, within
    or beyond its noise) is a normal outcome: 0, or 1 with `strict`. A candidate below a bar of its own is 1."""
    if decision["promoted"]:
        return 0, "promoted"
    if decision.get("same_as_promoted"):
        return 0, "the promoted model is the one trained (the same weights); kept it as it is"
    own = [c["check"] for sc in decision["scenarios"].values() for c in sc["checks"]
           if not c["ok"] and not c["check"].endswith("_vs_promoted")]
    if own:
        return 1, f"NOT promoted: the new model fails {', '.join(sorted(set(own)))}"
    why = "; ".join(f"{name}: {said}" for name, sc in decision["scenarios"].items() if (said := behind(sc["checks"])))
    return (1 if strict else 0), ("kept the promoted model: the new one is not better than it beyond the noise of "
                                  f"the comparison ({why})" if why else "kept the promoted model: the new one is "
                                  "not better than it")


def promoted_of(source: str | Path, artifacts_root: Path) -> Path:
    """The promoted folder `--from` names: a promoted folder itself, a layout folder's, or a layout name's
    (ARTIFACTS/<name>/promoted); refused, naming what was looked for, when it holds no model card."""
    p = Path(source)
    for cand in (p, paths.promoted_dir(artifacts_of(p, artifacts_root)),
                 paths.promoted_dir(Path(artifacts_root) / p.name)):
        if paths.card_json(cand).is_file():
            return cand
    raise LayoutError(f"--from {source}: no promoted model found (looked for {paths.card_json(p)} and "
                      f"{paths.promoted_card(Path(artifacts_root) / p.name)}); expected a layout whose "
                      f"`make layout` has promoted a model")


def start_model(run: Run, source, artifacts_root: Path) -> tuple[Path | None, str]:
    """(the promoted folder to start training from, or None to train from scratch; what to say)."""
    if source is not None:
        promoted = promoted_of(source, artifacts_root)
        return promoted, f"starting from {promoted} (--from {source})"
    card = run.card()
    changed = changed_roles(run.inputs, card) if card is not None else []
    if not changed:
        return None, ""
    return paths.promoted_dir(run.out), (f"the layout changed since its promoted model ({', '.join(changed)} differ "
                                         f"from {paths.promoted_card(run.out)}): adapting from that model instead "
                                         f"of starting over")


def trained_on_digest(run: Run) -> str | None:
    """core.grid.layout_digest of the layout.npz the layout's promoted model was trained on, read before ingest
    rewrites it; None when the file is gone or is not that one (its SHA-256 is not the card's)."""
    from .core.grid import layout_digest
    npz = paths.layout_npz(run.out)
    sha = run.files.sha256(npz)
    if sha is None or sha != run.card().get("layout_npz_sha256"):
        return None
    return layout_digest(load_layout(npz))


def gains_attribute_head(run: Run) -> bool:
    """Whether train.attributes asks for a network that reads attributes where the promoted one (fast or floor)
    reads none: then the promoted model is the start (stages/train.py trains its new head alone), not a
    scratch run."""
    models = [sc.get("model_config", {}) for sc in (run.card() or {}).get("scenarios", {}).values()]
    return run.settings.train.attributes and any(m.get("preset") in ("fast", "floor") and not m.get("attributes")
                                                 for m in models)


def same_layout(run: Run, start: dict) -> bool:
    """Whether the layout ingest just built is the one the promoted model was trained on: by content
    (layout_digest) where the old layout.npz was there to read, else by the card's layout.npz SHA-256
    (which a change of the file's format alone also fails: then the model is adapted, all of it kept)."""
    from .core.grid import layout_digest
    if start["digest"] is not None:
        return start["digest"] == layout_digest(load_layout(paths.layout_npz(run.out)))
    return run.card().get("layout_npz_sha256") == run.files.sha256(paths.layout_npz(run.out))


def run_one(layout_dir: str, artifacts_root: str) -> dict:
    """`make layout` of one folder, as `layouts` runs each: its output into ARTIFACTS/<layout>/layout.log;
    {exit status, what happened, the gate's accuracy per scenario}. A refused layout raises its LayoutError."""
    from contextlib import redirect_stderr, redirect_stdout
    out = artifacts_of(Path(layout_dir), Path(artifacts_root))
    out.mkdir(parents=True, exist_ok=True)
    with open(paths.layout_log(out), "w") as log, redirect_stdout(log), redirect_stderr(log):
        status = run(Path(layout_dir), Path(artifacts_root))
    decision = json.loads(paths.gate_json(out).read_text())
    return {"status": status, "what": outcome(decision)[1],
            "accuracy": {n: sc["metrics"]["accuracy_pending"] for n, sc in decision["scenarios"].items()}}


def run_many(layout_dirs: list[Path], artifacts_root: Path = Path("artifacts"), ray: str = "auto") -> int:
    """`python -m pipeline layouts DIR...`: run_one for every folder, each a task (cluster.fan_out), then one
    table. A layout that fails does not stop the others; a rerun skips or resumes what each left. Exit 0 when
    every layout ends as `make layout` would exit 0, else 1."""
    from .cluster import fan_out
    dirs = [Path(d).resolve() for d in layout_dirs]
    root = Path(artifacts_root).resolve()
    done = fan_out(run_one, [(str(d), str(root)) for d in dirs], [d.name for d in dirs], ray, "layouts")
    print("| layout | result | time | accuracy (pending) |\n|---|---|---|---|")
    for d in done:
        if d.error is not None:
            print(f"| {d.name} | refused: {d.error} | {d.seconds:.0f} s | |")
        else:
            acc = ", ".join(f"{n} {a:.4f}" for n, a in d.value["accuracy"].items())
            print(f"| {d.name} | {d.value['what']} | {d.seconds:.0f} s | {acc} |")
    print(f"logs: {paths.layout_log(root / '<layout>')}")
    return 0 if all(d.error is None and d.value["status"] == 0 for d in done) else 1


def run(layout_dir: Path, artifacts_root: Path = Path("artifacts"), strict: bool = False, source=None) -> int:
    """`source`: `--from`, the layout (name or folder) or promoted folder whose model training starts from."""
    layout_dir = Path(layout_dir)
    if not layout_dir.is_dir():
        raise LayoutError(f"{layout_dir}: layout folder not found; expected a folder with map.yaml and tasks.yaml")
    out = artifacts_of(layout_dir, artifacts_root)
    with layout_lock(out, "make layout"):
        return _run(layout_dir, artifacts_root, out, strict, source)


def _run(layout_dir: Path, artifacts_root: Path, out: Path, strict: bool, source=None) -> int:
    from .stages import evaluate, gate, ingest, report, scenarios, segment, train
    run = begin_run(layout_dir, out)            # the settings, the layout's files, the stamps, the card
    stamps = run.stamps
    init, said = start_model(run, source, artifacts_root)
    start = {"init": init, "ids": source_layout_ids(init) if init is not None else None,   # before ingest
             "digest": trained_on_digest(run) if init is not None and source is None else None}
    init_sha = None                             # rewrites the layout.npz the ids may come from
    runners = {"ingest": lambda: ingest.run(layout_dir, artifacts_root),
               "segment": lambda: segment.run(layout_dir, artifacts_root),
               "scenarios": lambda: scenarios.run(layout_dir, artifacts_root),
               "train": lambda: train.run(layout_dir, artifacts_root, init_from=start["init"], source_ids=start["ids"]),
               "evaluate": lambda: evaluate.run(layout_dir, artifacts_root),
               "gate": lambda: gate.run(layout_dir, artifacts_root)}
    outputs = stage_outputs(out, [sc.name for sc in run.settings.scenarios])
    t_all = time.perf_counter()
    timings = {}
    for st in GRAPH:
        name = st.name
        if name == "segment" and start["init"] is not None:       # ingest has run (or was up to date)
            if source is None and same_layout(run, start) and not gains_attribute_head(run):
                start["init"] = None            # the files changed, the layout did not (a comment, a training
                                                # setting): nothing to adapt, train anew
            else:
                if source is None and same_layout(run, start):
                    said = (f"train.attributes is on and the promoted model in {start['init']} reads no attributes: "
                            f"it gains the attribute head, and only the head trains")
                print(f"[adapt] {said}")
                init_sha = run.files.sha256(paths.card_json(start["init"]))
        fp = fingerprint(run, st)
        # a start model not yet trained from (its card's SHA-256) makes the train stage run
        restart = name == "train" and init_sha is not None and stamps.get("train_from") != init_sha
        missing = [p for p in outputs[name] if not p.exists()]
        if stamps.get(name) == fp and not restart and not missing:
            print(f"[{name}] up to date, skipped")
            continue
        t0 = time.perf_counter()
        print(f"[{name}]" + (f" up to date but {missing[0]} is missing: running it again"
                             if stamps.get(name) == fp and not restart and missing else ""))
        result = runners[name]()
        timings[name] = time.perf_counter() - t0
        run.files.forget(outputs[name])         # what it wrote is hashed anew (a promoted card: by its identity)
        stamps[name] = fingerprint(run, st)
        if name == "train" and init_sha is not None:
            stamps["train_from"] = init_sha
        elif name == "train":
            stamps.pop("train_from", None)
        if name == "gate" and not (result["promoted"] or result.get("same_as_promoted")):
            stamps.pop(name)
        write_json(paths.stamps_json(out), stamps)
    decision = json.loads(paths.gate_json(out).read_text())
    index = report.run(out, out.name, decision, run.card())
    total = time.perf_counter() - t_all
    print(f"[report] {index}")
    status, what = outcome(decision, strict)
    print(f"layout {out.name}: {what} in {total:.0f} s ({', '.join(f'{k} {v:.0f} s' for k, v in timings.items())})")
    return status
