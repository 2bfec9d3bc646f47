"""Training and evaluating codecs on the throw databases."""

from __future__ import annotations

import numpy as np

from latent_wrappers.codecs import AECodec, AETrainConfig, Codec, PCACodec, reconstruction_metrics
from latent_wrappers.databases import ThrowDatabase, load_database

HOLDOUT = 0.1  # fraction of a database held out from training, for evaluation


def holdout_split(n: int, seed: int = 0, fraction: float = HOLDOUT) -> tuple[np.ndarray, np.ndarray]:
    """Seeded ``(train, held_out)`` index arrays."""
    order = np.random.default_rng([seed, n]).permutation(n)
    n_out = max(1, int(round(fraction * n)))
    return np.sort(order[n_out:]), np.sort(order[:n_out])


def train_codec(
    database: str | ThrowDatabase,
    latent: int,
    kind: str = "ae",
    seed: int = 0,
    config: AETrainConfig | None = None,
) -> Codec:
    """Train an ``"ae"`` or ``"pca"`` codec on a database minus its held-out tenth."""
    db = load_database(database) if isinstance(database, str) else database
    train, held = holdout_split(len(db), seed)
    if kind == "ae":
        codec = AECodec.fit(db.theta[train], latent, config or AETrainConfig(seed=seed), source=db.name)
    elif kind == "pca":
        codec = PCACodec.fit(db.theta[train], latent, source=db.name)
    else:
        raise ValueError(f"codec kind must be 'ae' or 'pca', got {kind!r}")
    codec.info["held_out"] = held.tolist()
    codec.info["seed"] = seed
    return codec


def evaluate_codec(codec: Codec) -> dict[str, dict[str, float]]:
    """Metrics (eq. 14-16) on the codec's held-out throws and on all of D_AE."""
    out = {}
    if codec.source and codec.info.get("held_out"):
        db = load_database(codec.source)
        out["held_out"] = reconstruction_metrics(codec, db.theta[np.asarray(codec.info["held_out"])])
    out["D_AE"] = reconstruction_metrics(codec, load_database("D_AE").theta)
    return out
