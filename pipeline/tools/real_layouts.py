"""Assemble layout folders for the real maps in ../shared/maps with the annotations in tests/annotations.

The maps stay out of the repository: each folder's map.yaml is the original with `image` pointing at
the shared image by absolute path. Writes build/layouts/<map name>/{map.yaml, tasks.yaml, layout.yaml}.
Run: python -m pipeline.tools.real_layouts [SHARED_MAPS_DIR]  ->  then `make layout LAYOUT=build/layouts/<name>`
"""
import shutil
import sys
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[2]
MAPS = {"isaac_iw_hub_warehouse": "iw_hub_warehouse_navigation.yaml", "nav2_warehouse": "warehouse.yaml"}


def assemble(name: str, maps_dir: Path, out_root: Path) -> Path:
    src = maps_dir / name / MAPS[name]
    doc = yaml.safe_load(src.read_text())
    doc["image"] = str((src.parent / doc["image"]).resolve())
    out = out_root / name
    out.mkdir(parents=True, exist_ok=True)
    (out / "map.yaml").write_text(f"# {src} with its image by absolute path\n" + yaml.safe_dump(doc, sort_keys=False))
    for f in ("tasks.yaml", "layout.yaml"):
        shutil.copyfile(ROOT / "tests" / "annotations" / name / f, out / f)
    return out


def main(argv: list[str]) -> int:
    maps_dir = Path(argv[0]) if argv else ROOT.parent / "shared" / "maps"
    if not maps_dir.is_dir():
        print(f"error: {maps_dir}: shared maps folder not found; pass its path", file=sys.stderr)
        return 2
    for name in MAPS:
        print(f"{assemble(name, maps_dir, ROOT / 'build' / 'layouts')}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
