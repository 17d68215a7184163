import json
import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
SHARED = Path(os.environ.get("GRANWORK_SHARED", REPO.parent / "shared"))
REFERENCE = SHARED / "reference"


def reference(name: str):
    path = REFERENCE / name
    if not path.exists():
        pytest.fail(f"reference data {path} is missing (set GRANWORK_SHARED to the shared/ folder)")
    return json.loads(path.read_text())


@pytest.fixture(scope="session")
def best_seed1():
    """The best published seed-1 material (REFERENCE.md: G = 1.0355, 1.1536, 0.8584, 0.1533)."""
    return reference("single_nand_seed1.json")["materials"][0]
