"""Stage 5, evaluate: a trained model against the oracle on freshly drawn states.

Reads:  artifacts/<layout>/{layout.npz, segment.npz, train/<scenario>/model.pt}
Writes: artifacts/<layout>/eval/<scenario>.json, logs/evaluate-*.mcap; while it runs,
        eval/chunks/<scenario>-<key>/<i>.npz (removed at the end)

Per scenario, on `gate.eval_states` fresh states (a seed stream no training set uses): accuracy
against the oracle with the argmax over all slots (as in the paper) and over the pending slots only;
the errors split into wrong aisle and right aisle but wrong task; TISA of the model (pending
argmax, the decision dispatch makes), the oracle, STD and a random pending choice; and the extra
path length of the model's choices over the oracle's. Then, on fresh states with attributes drawn as
settings.mix says, the accuracy against the extended rule per attribute class (core.metrics.accuracy_by_class;
docs/attributes.md).

The states are evaluated in chunks (core.metrics.EVAL_CHUNK), each chunk's decisions saved as it
finishes (artifacts.EvalChunks), so a killed run resumes from the chunks done and ends with the same
results as an uninterrupted one; the log's /log says from how many chunks it resumed.
"""
from __future__ import annotations

import shutil
from pathlib import Path

from ..artifacts import paths
from ..artifacts.atomic import write_json
from ..artifacts.begin import begin
from ..artifacts.chunks import resumed_chunks
from ..artifacts.lock import layout_lock
from ..artifacts.models import load_model
from ..artifacts.npz import load_layout, load_regions
from ..artifacts.paths import need
from ..artifacts.provenance import provenance
from ..core.metrics import accuracy_by_class, eval_states, evaluate_model
from ..core.states import frame_of


def run(layout_dir, artifacts_root=None, progress: bool = True) -> dict:
    settings, out, log = begin("evaluate", Path(layout_dir), Path(artifacts_root or "artifacts"))
    results = {}
    with log, layout_lock(out, "evaluate"):                # one run a layout folder, as train and gate take
        grid = load_layout(paths.layout_npz(out))
        regions = load_regions(out)
        frame = frame_of(grid)
        paths.eval_dir(out).mkdir(exist_ok=True)
        for sc in settings.scenarios:
            path = need(paths.model_pt(out, sc.name))
            log.add_input(f"model-{sc.name}", path)
            net, _, saved = load_model(path, grid, regions, frame)
            chunks = resumed_chunks(out, sc, path, settings, next(net.parameters()).device, log,
                                    (lambda said: print(f"evaluate {grid.name}: {said}")) if progress else None)
            m = {"scenario": sc.name, "vehicles": sc.vehicles, "pending": sc.pending,
                 **evaluate_model(net, grid, frame, eval_states(grid, sc, settings, f"  draw {sc.name}" if progress else None),
                                  settings.seed, chunks,
                                  lambda i, n, reused, sc=sc: log.progress(f"/eval/{sc.name}/chunks", i, of=n,
                                                                           reused=int(reused)),
                                  f"  evaluate {sc.name}" if progress else None),
                 "by_attribute_class": accuracy_by_class(net, grid, frame, sc, settings),
                 **provenance(out, path, settings),
                 # the model training started from (a pretrained or another layout's), and its zero-shot accuracy
                 **({"started_from": saved["started_from"]} if saved.get("started_from") else {})}
            results[sc.name] = m
            log.log(f"/eval/{sc.name}", {"stage": "evaluate", "metrics": m}, "pipeline.Metrics")
            write_json(paths.eval_json(out, sc.name), m)
            if progress:
                print(f"evaluate {grid.name} {sc.name}: accuracy {m['accuracy_pending']:.4f} (pending) / "
                      f"{m['accuracy_all_slots']:.4f} (all slots) on {m['states']} states; TISA model "
                      f"{m['tisa_model']:.3f}, oracle {m['tisa_oracle']:.3f}, STD {m['tisa_std']:.3f}, "
                      f"random {m['tisa_random']:.3f}")
                print(f"evaluate {grid.name} {sc.name}: with attributes (settings.mix), accuracy against the "
                      f"extended rule " + ", ".join(f"{k} {v['accuracy']:.4f} of {v['states']}" for k, v in
                                                    m["by_attribute_class"].items() if v["states"]))
                if "zero_shot_holdout_acc" in m.get("started_from", {}):
                    how = "fine-tuned from" if m["started_from"].get("trained", True) else "not trained: kept as it is,"
                    print(f"evaluate {grid.name} {sc.name}: {how} {m['started_from']['path']}, whose "
                          f"zero-shot held-out accuracy here was {m['started_from']['zero_shot_holdout_acc']:.4f}")
        log.metrics(results)
        shutil.rmtree(paths.eval_chunks(out), ignore_errors=True)   # this run's are in the results; others are stale
    return results

