"""Every path under artifacts/: the one place where the name of an artifact's file or folder is spelled.

A stage asks here for the file it reads or writes (`paths.layout_npz(out)`, `paths.model_pt(out, "s1")`)
and never joins a name of its own onto a folder (STYLE.md, habit 12; tests/test_paths.py checks it).
`out` is a layout's folder, artifacts/<layout folder name>/ (artifacts_of); a `folder` is a promoted or
pretrain folder, which hold the same card. Folders are not made here: the stage that writes one makes it.

The names as the stage graph (stages.GRAPH) spells them, relative to `out`, are the constants; `{s}`
stands for a scenario's name there.
"""
from __future__ import annotations

from pathlib import Path

from ..config.errors import LayoutError

# ---------------------------------------------------------------- artifacts/<layout>/, by the stage writing it

LAYOUT_NPZ = "layout.npz"                     # ingest: the planning grid, pick cells, path distances
SEGMENT_NPZ = "segment.npz"                   # segment: the aisle regions
SEGMENT_PNG = "segment.png"                   # segment: its preview
SCENARIOS = "scenarios"                       # scenarios: <s>-{train,test}.npz and <s>-samples.png
DATASET = SCENARIOS + "/{s}-{split}.npz"
TRAIN = "train"                               # train: train/<s>/{checkpoint.pt, model.pt}
MODEL_PT = "model.pt"
CHECKPOINT_PT = "checkpoint.pt"
TRAINED = TRAIN + "/{s}/" + MODEL_PT
EVAL = "eval"                                 # evaluate: eval/<s>.json; eval/chunks/ while one runs
EVAL_JSON = EVAL + "/{s}.json"
PROMOTED, PREV = "promoted", "promoted.prev"  # gate: promoted/{model-<s>.pt, card.json}, the one before
CARD = "card.json"
PROMOTED_CARD = PROMOTED + "/" + CARD
GATE_JSON = "gate.json"                       # gate: its decision
STAMPS_JSON = "stamps.json"                   # make layout: each stage's fingerprint when it last ran
LAYOUT_LOG = "layout.log"                     # `layouts`: one layout's make layout output
REPORT, LOGS, SIM = "report", "logs", "sim"   # report (and coverage), every stage's MCAP, simulate
RETRAIN, PROPOSE = "retrain", "propose"
LOCK, LOCK_HOLDER = ".lock", "lock.json"      # the run processing the layout (artifacts.lock)

# ---------------------------------------------------------------- a pretrain folder (ARTIFACTS/pretrained/)

PRETRAINED = MODEL_PT                         # its one model, for every scenario
PRETRAINED_DIR = "pretrained"                 # ARTIFACTS/pretrained/: the one train.pretrained "auto" starts from
PRETRAINED_MODEL = "../" + PRETRAINED_DIR + "/" + PRETRAINED     # as the stage graph sees it from `out`


def artifacts_of(layout_dir: Path, artifacts_root: Path) -> Path:
    """artifacts/<layout folder name>/ for a layout folder anywhere on disk."""
    return Path(artifacts_root) / Path(layout_dir).resolve().name


def need(path: Path) -> Path:
    """`path`, or a clear error naming it and what makes it."""
    if not Path(path).exists():
        raise LayoutError(f"{path}: not found; run the earlier stages first (make layout runs them all)")
    return Path(path)


# ---------------------------------------------------------------- ingest, segment, scenarios

def layout_npz(out: Path) -> Path:
    return Path(out) / LAYOUT_NPZ


def segment_npz(out: Path) -> Path:
    return Path(out) / SEGMENT_NPZ


def segment_png(out: Path) -> Path:
    return Path(out) / SEGMENT_PNG


def scenarios_dir(out: Path) -> Path:
    return Path(out) / SCENARIOS


def dataset(out: Path, scenario: str, split: str) -> Path:
    """scenarios/<scenario>-<split>.npz: the labelled states of a split ("train", "test")."""
    return Path(out) / DATASET.format(s=scenario, split=split)


def datasets(out: Path) -> list[Path]:
    """Every labelled-states file of the layout, sorted (the card's `datasets`)."""
    return sorted(scenarios_dir(out).glob("*.npz"))


def samples_png(out: Path, scenario: str) -> Path:
    return scenarios_dir(out) / f"{scenario}-samples.png"


def samples_pngs(out: Path) -> list[Path]:
    return sorted(scenarios_dir(out).glob("*-samples.png"))


# ---------------------------------------------------------------- train, evaluate

def train_dir(out: Path, scenario: str) -> Path:
    """train/<scenario>/ of a layout, or of a retrain round (the same folders under retrain/round-<k>/)."""
    return Path(out) / TRAIN / scenario


def model_pt(out: Path, scenario: str) -> Path:
    """train/<scenario>/model.pt: the scenario's trained model."""
    return train_dir(out, scenario) / MODEL_PT


def checkpoint_pt(folder: Path) -> Path:
    """The training checkpoint in `folder` (a train/<scenario>/ folder, or a pretrain folder)."""
    return Path(folder) / CHECKPOINT_PT


def eval_dir(out: Path) -> Path:
    return Path(out) / EVAL


def eval_json(out: Path, scenario: str) -> Path:
    """eval/<scenario>.json: the scenario's metrics with their provenance."""
    return Path(out) / EVAL_JSON.format(s=scenario)


def eval_chunks(out: Path) -> Path:
    """eval/chunks/: the decisions of unfinished evaluations, a folder per evaluation (artifacts.chunks)."""
    return eval_dir(out) / "chunks"


# ---------------------------------------------------------------- promoted/, its card, the gate

def promoted_dir(out: Path) -> Path:
    return Path(out) / PROMOTED


def prev_dir(out: Path) -> Path:
    """promoted.prev/: the model the last promotion replaced (promote --rollback restores it)."""
    return Path(out) / PREV


def card_json(folder: Path) -> Path:
    """The model card of a promoted or pretrain folder."""
    return Path(folder) / CARD


def promoted_card(out: Path) -> Path:
    return card_json(promoted_dir(out))


def model_file(scenario: str) -> str:
    """model-<scenario>.pt: a scenario's weights file in a promoted folder (and the card's `weights` key)."""
    return f"model-{scenario}.pt"


def scenario_model(folder: Path, scenario: str) -> Path:
    """A scenario's model in a promoted folder (or in a retrain round's folder, named as it will be promoted)."""
    return Path(folder) / model_file(scenario)


def scenario_models(folder: Path) -> list[Path]:
    """Every scenario's model in a promoted folder, sorted."""
    return sorted(Path(folder).glob(model_file("*")))


def gate_json(out: Path) -> Path:
    return Path(out) / GATE_JSON


def stamps_json(out: Path) -> Path:
    return Path(out) / STAMPS_JSON


def layout_log(out: Path) -> Path:
    return Path(out) / LAYOUT_LOG


def lock_file(out: Path) -> Path:
    return Path(out) / LOCK


def lock_holder(out: Path) -> Path:
    return Path(out) / LOCK_HOLDER


# ---------------------------------------------------------------- a pretrain folder

def pretrained_dir(artifacts_root: Path) -> Path:
    """ARTIFACTS/pretrained/: the pretrained floor model make layout starts floor-preset layouts from."""
    return Path(artifacts_root) / PRETRAINED_DIR


def pretrained_model(folder: Path) -> Path:
    """A pretrain folder's model.pt."""
    return Path(folder) / PRETRAINED


def head_checkpoint(folder: Path) -> Path:
    """A pretrain folder's checkpoint of its attribute head's epochs (pretrain.head_epochs), beside the floors'."""
    return Path(folder) / ("head-" + CHECKPOINT_PT)


def pretrain_report(folder: Path) -> Path:
    return Path(folder) / "report.md"


def floors_dir(folder: Path) -> Path:
    """A pretrain folder's floors/: one synth layout folder per floor."""
    return Path(folder) / "floors"


def floor_dir(folder: Path, name: str) -> Path:
    return floors_dir(folder) / name


def floor_json(floor: Path) -> Path:
    """A drawn floor's floor.json (the seed it was drawn from)."""
    return Path(floor) / "floor.json"


# ---------------------------------------------------------------- a paper_gpu folder (make paper-gpu's OUT)

PAPER_GPU_DIR = "paper_gpu"                   # ARTIFACTS/paper_gpu/: make paper-gpu's default OUT
FIGURE5_PNG = "figure5.png"                   # the paper's Figure 5 (results.json names it)


def paper_gpu_dir(artifacts_root: Path) -> Path:
    return Path(artifacts_root) / PAPER_GPU_DIR


def measure_json(folder: Path) -> Path:
    """The rates measured on the device (and the CPU) before the run is planned."""
    return Path(folder) / "measure.json"


def plan_json(folder: Path) -> Path:
    """The epochs planned for the budget; a rerun into the same folder resumes it."""
    return Path(folder) / "plan.json"


def results_json(folder: Path) -> Path:
    return Path(folder) / "results.json"


def figure5_png(folder: Path) -> Path:
    return Path(folder) / FIGURE5_PNG


def curves_json(folder: Path, scenario: str) -> Path:
    """One row per epoch of a scenario's training (and curves_csv, the same rows)."""
    return Path(folder) / f"curves-{scenario}.json"


def curves_csv(folder: Path, scenario: str) -> Path:
    return Path(folder) / f"curves-{scenario}.csv"


def paper_checkpoint(folder: Path, scenario: str) -> Path:
    """A scenario's checkpoint in a paper_gpu folder (a pretrain or layout folder keeps one per train/<s>/)."""
    return Path(folder) / f"checkpoint-{scenario}.pt"


# ---------------------------------------------------------------- report (and coverage), logs, sim, propose

def report_dir(out: Path) -> Path:
    return Path(out) / REPORT


def report_index(out: Path) -> Path:
    return report_dir(out) / "index.md"


def report_figure(out: Path, name: str) -> Path:
    """report/<name>.png: one of the report's figures ("curves", "tisa", "accuracy", "coverage")."""
    return report_dir(out) / f"{name}.png"


def report_copy(out: Path, source: Path) -> Path:
    """Where the report keeps its copy of segment.png or of a scenario's samples (samples-<s>-samples.png)."""
    source = Path(source)
    return report_dir(out) / (source.name if source.name == SEGMENT_PNG else f"samples-{source.name}")


def report_samples(out: Path) -> list[Path]:
    return sorted(report_dir(out).glob("samples-*.png"))


def coverage_json(out: Path) -> Path:
    """report/coverage.json: written by coverage, read by report."""
    return report_dir(out) / "coverage.json"


def coverage_md(out: Path) -> Path:
    return report_dir(out) / "coverage.md"


def logs_dir(out: Path) -> Path:
    """logs/: every run's MCAP audit log."""
    return Path(out) / LOGS


def sim_dir(out: Path) -> Path:
    """sim/: simulate's summaries and tables."""
    return Path(out) / SIM


def sim_summary(out: Path, policy: str, seed: int) -> Path:
    """sim/<policy>-seed<S>.json: one shift's summary."""
    return sim_dir(out) / f"{policy}-seed{seed}.json"


def sim_shifts(out: Path) -> Path:
    """sim/shifts/: each finished shift of --compare and --sweep, by its key."""
    return sim_dir(out) / "shifts"


def sim_shift(out: Path, policy: str, seed: int, key: str) -> Path:
    return sim_shifts(out) / f"{policy}-seed{seed}-{key}.json"


def sim_compare_md(out: Path) -> Path:
    """sim/compare.md: --compare's table."""
    return sim_dir(out) / "compare.md"


def sim_compare_png(out: Path) -> Path:
    """sim/compare.png: --compare's figure."""
    return sim_dir(out) / "compare.png"


def sim_sweep(out: Path) -> Path:
    """sim/sweep.md: --sweep's table."""
    return sim_dir(out) / "sweep.md"


def propose_dir(out: Path) -> Path:
    """propose/: the proposal's preview and report."""
    return Path(out) / PROPOSE


def propose_preview(out: Path) -> Path:
    return propose_dir(out) / "preview.png"


def propose_report(out: Path) -> Path:
    return propose_dir(out) / "report.md"


# ---------------------------------------------------------------- retrain/: a run, its rounds, a file per step

def retrain_dir(out: Path) -> Path:
    return Path(out) / RETRAIN


def retrain_run(out: Path) -> Path:
    """retrain/run.json: the request a run is for and its first round (a killed run resumes it)."""
    return retrain_dir(out) / "run.json"


def round_dir(out: Path, k: int) -> Path:
    return retrain_dir(out) / f"round-{k:03d}"


def rounds(out: Path) -> list[Path]:
    """Every retrain/round-<k>/ folder, in the order glob gives them."""
    return list(retrain_dir(out).glob("round-*"))


def round_number(folder: Path) -> int:
    return int(Path(folder).name.split("-")[1])


def gathered_npz(round_dir: Path) -> Path:
    """1. Gather: the round's states and the promoted model's confidence on each."""
    return Path(round_dir) / "gathered.npz"


def sources_json(round_dir: Path) -> Path:
    return Path(round_dir) / "sources.json"


def selected_npz(round_dir: Path) -> Path:
    """2-3. Select and label: the states chosen, with the oracle's labels."""
    return Path(round_dir) / "selected.npz"


def selected_files(out: Path) -> list[Path]:
    """Every round's selected.npz so far, sorted: the states a fine-tune aggregates."""
    return sorted(retrain_dir(out).glob("round-*/" + selected_npz(".").name))


def attributed_npz(round_dir: Path) -> Path:
    """1-3. The logged states with attributes the attribute head learns, whole (retrain.head_epochs)."""
    return Path(round_dir) / "attributed.npz"


def attributed_files(out: Path) -> list[Path]:
    """Every round's attributed.npz so far, sorted: the states with attributes a head's fine-tune aggregates."""
    return sorted(retrain_dir(out).glob("round-*/" + attributed_npz(".").name))


def heldout_npz(round_dir: Path) -> Path:
    return Path(round_dir) / "heldout.npz"


def round_eval(round_dir: Path) -> Path:
    return Path(round_dir) / "eval.json"


def decision_json(round_dir: Path) -> Path:
    return Path(round_dir) / "decision.json"


def result_json(round_dir: Path) -> Path:
    """The round's result: once written, the round is done."""
    return Path(round_dir) / "result.json"
