"""Shared fixtures and the engine-availability markers."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def run_cli(
    *args: str, cwd: Path | None = None, timeout: float = 600
) -> subprocess.CompletedProcess:
    """Run ``python -m hmpnm ARGS`` in a fresh process, capturing its output."""
    env = dict(os.environ, PYTHONWARNINGS="ignore")
    return subprocess.run(
        [sys.executable, "-m", "hmpnm", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        env=env,
        timeout=timeout,
    )


@pytest.fixture
def cli():
    return run_cli


def _engine_missing(marker: str) -> str | None:
    """Why an engine marker's engine is absent here (None if present)."""
    from hmpnm.backends import get

    name = {"requires_yade": "yade", "requires_liggghts": "liggghts"}[marker]
    try:
        cls = get(name)
    except Exception as exc:
        return str(exc)
    return None if cls.available() else cls.unavailable_reason()


def pytest_collection_modifyitems(config, items):
    """Skip requires_yade / requires_liggghts tests only where the engine is absent."""
    reasons: dict[str, str | None] = {}
    for item in items:
        for marker in ("requires_yade", "requires_liggghts"):
            if item.get_closest_marker(marker):
                if marker not in reasons:
                    reasons[marker] = _engine_missing(marker)
                if reasons[marker]:
                    item.add_marker(pytest.mark.skip(reason=f"{marker}: {reasons[marker]}"))


def assert_png_not_blank(path: Path, min_w: int = 600, min_h: int = 400) -> None:
    """The PNG exists, has a real size and real content (many colours, ink)."""
    import numpy as np
    from matplotlib import image

    img = image.imread(path)
    h, w = img.shape[:2]
    assert w >= min_w and h >= min_h, (path, w, h)
    rgb = img[..., :3]
    assert np.mean(np.any(rgb < 0.95, axis=-1)) > 0.03, path
    assert len(np.unique((rgb * 255).astype(int).reshape(-1, 3), axis=0)) > 30, path
