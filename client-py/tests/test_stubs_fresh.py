"""The committed protobuf/gRPC stubs match what proto/ generates now."""

from __future__ import annotations

import filecmp
import importlib.util
import sys
from pathlib import Path

CLIENT_DIR = Path(__file__).resolve().parent.parent
STUBS = CLIENT_DIR / "src" / "explorer_client" / "_proto"


def _gen_stubs_module():
    spec = importlib.util.spec_from_file_location("gen_stubs", CLIENT_DIR / "scripts" / "gen_stubs.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["gen_stubs"] = module
    spec.loader.exec_module(module)
    return module


def test_committed_stubs_are_fresh(tmp_path: Path) -> None:
    gen = _gen_stubs_module()
    fresh = tmp_path / "_proto"
    gen.generate(fresh)
    committed = sorted(p.name for p in STUBS.iterdir() if p.is_file() and p.suffix in (".py", ".pyi"))
    generated = sorted(p.name for p in fresh.iterdir() if p.is_file())
    stale = [name for name in generated if name not in committed or not filecmp.cmp(STUBS / name, fresh / name, shallow=False)]
    extra = [name for name in committed if name not in generated]
    assert not stale and not extra, (
        f"the committed stubs in {STUBS} are stale (differ: {stale}, no longer generated: {extra}); "
        f"regenerate them with `{gen.REGENERATE_COMMAND}` (from the repository root) and commit the result"
    )


def test_stubs_use_package_relative_imports() -> None:
    for path in STUBS.glob("*.py*"):
        for line in path.read_text().splitlines():
            assert not line.startswith("from explorer.v1 import"), f"{path.name}: {line}"
