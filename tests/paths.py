"""Where the project and the test data live, for tests at any depth."""

from __future__ import annotations

from pathlib import Path

PROJECT_ROOT = Path(__file__).resolve().parents[1]
TEST_CHARTS = PROJECT_ROOT / "tests" / "charts"
