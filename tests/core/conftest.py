from pathlib import Path

import numpy as np
import pandas as pd
import pytest

SHARED = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "label_ranking"


def load_kebi(name: str):
    """A KEBI label-ranking benchmark: features X and best-first rankings (from rank positions)."""
    path = SHARED / f"{name}.csv"
    if not path.exists():
        path = SHARED / f"{name}.csv.gz"
    df = pd.read_csv(path)
    feats = [c for c in df.columns if c.startswith("A")]
    labels = [c for c in df.columns if c.startswith("L")]
    positions = df[labels].to_numpy() - 1  # rank position of each label, 0 = best
    rankings = np.argsort(positions, axis=1, kind="stable")
    return df[feats].to_numpy(np.float32), rankings


@pytest.fixture
def kebi():
    if not SHARED.exists():
        pytest.fail(f"shared test data missing at {SHARED}; it ships beside the repository")
    return load_kebi
