"""What every stage (and the dispatch and simulate commands) does first: resolve the layout's artifact
folder, its settings and its audit log in logs/.

A stage calls `begin(...)` inside a `with` block; bad settings are recorded in the log of the
refused attempt before the error reaches the user. Here, below stages/, sim/ and serve/, because all
three start runs with it; it stands on the settings, the paths and audit's log.
"""
from __future__ import annotations

from pathlib import Path

from ..audit import AuditLog
from ..config import LayoutError, Settings, load_settings
from . import paths


def begin(stage: str, layout_dir: Path, artifacts_root: Path, overrides: dict | None = None,
          extra_config: dict | None = None) -> tuple[Settings, Path, AuditLog]:
    layout_dir = Path(layout_dir)
    out = paths.artifacts_of(layout_dir, artifacts_root)
    inputs = {name: layout_dir / name for name in ("layout.yaml",) if (layout_dir / name).exists()}
    try:
        settings = load_settings(layout_dir, overrides)
    except LayoutError as exc:
        refused = {"layout_dir": str(layout_dir), **(extra_config or {})}
        with AuditLog(paths.logs_dir(out), stage, refused, inputs) as log:
            log.error(str(exc), kind="LayoutError")
            log.close("error")
        raise
    config = {"layout_dir": str(layout_dir), "artifacts": str(out), **settings.to_dict(), **(extra_config or {})}
    return settings, out, AuditLog(paths.logs_dir(out), stage, config, inputs, seed=settings.seed)
