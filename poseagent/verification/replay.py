"""Step-by-step replay of the geometric verifier over a route, from ``poseagent verify eval``.

In the agent the geometric verifier compares each candidate with the candidates verified before
it on the pair (its peer features, :data:`tools.verifiers.features.PEER_FEATURES`): the first
estimator of a route is judged alone, the second against the first, and so on. One prediction
per candidate made with *all* the pair's other candidates as peers (right for Verifier-only
selection, which runs everything) would let a policy replay see candidates the route has not run
yet. So ``verify eval`` also writes, per scene-disjoint fold, the fold's model and every table
candidate's evidence features and pose; :class:`GeometricReplay` recomputes only the cheap peer
columns for the peers a route has actually executed, and predicts with the model that never saw
the pair's scene.

Folder layout (``<verify eval out>/geometric_replay/``): ``replay.json`` (format, folds, feature
names), ``candidates.npz`` (``pair_keys``, ``estimators``, ``folds``, ``X``, ``R``, ``t``) and
``fold<k>.json`` (+ boosters) per fold.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tools.verifiers.features import FEATURE_NAMES, with_peers
from tools.verifiers.geometric import GeometricModel

REPLAY_FORMAT = "poseagent-geometric-replay/1"
REPLAY_DIR = "geometric_replay"


class ReplayUnavailableError(RuntimeError):
    """A replay folder is missing, of another format or of another feature set."""


class ReplayRowMissingError(ReplayUnavailableError, KeyError):
    """A candidate has no replay row: the replay comes from other tables than the evaluation.
    (Also a KeyError: it is a failed lookup.)"""

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else ""


def save_replay(
    out: Path,
    models: dict[int, GeometricModel],
    pair_keys: Sequence[str],
    estimators: Sequence[str],
    folds: Sequence[int],
    X: np.ndarray,
    R: np.ndarray,
    t: np.ndarray,
) -> None:
    """Write a replay folder (see the module docstring). Rows are working table candidates."""
    out.mkdir(parents=True, exist_ok=True)
    for fold, model in models.items():
        model.save(out / f"fold{fold}.json")
    np.savez_compressed(
        out / "candidates.npz",
        pair_keys=np.asarray(pair_keys, dtype=str),
        estimators=np.asarray(estimators, dtype=str),
        folds=np.asarray(folds, dtype=np.int64),
        X=np.asarray(X, dtype=np.float64),
        R=np.asarray(R, dtype=np.float64).reshape(-1, 3, 3),
        t=np.asarray(t, dtype=np.float64).reshape(-1, 3),
    )
    manifest = {
        "format": REPLAY_FORMAT,
        "folds": sorted(models),
        "feature_names": list(FEATURE_NAMES),
    }
    (out / "replay.json").write_text(json.dumps(manifest, indent=1) + "\n")


@dataclass
class GeometricReplay:
    """Out-of-fold geometric predictions for any route prefix (see the module docstring)."""

    models: dict[int, GeometricModel]
    rows: dict[tuple[str, str], int]
    """(pair key, estimator) → row of ``X``/``R``/``t``/``folds``."""
    folds: np.ndarray
    X: np.ndarray
    R: np.ndarray
    t: np.ndarray

    @classmethod
    def load(cls, folder: Path) -> GeometricReplay:
        manifest_path = folder / "replay.json"
        if not manifest_path.is_file():
            raise ReplayUnavailableError(
                f"no verifier replay at {folder} (run `poseagent verify eval` with the "
                "geometric verifier; it writes one beside predictions.csv)"
            )
        manifest = json.loads(manifest_path.read_text())
        if manifest.get("format") != REPLAY_FORMAT:
            raise ReplayUnavailableError(
                f"{manifest_path} has format {manifest.get('format')!r}, expected {REPLAY_FORMAT}"
            )
        if manifest.get("feature_names") != list(FEATURE_NAMES):
            raise ReplayUnavailableError(
                f"{manifest_path} was written for another feature set: rerun `poseagent verify "
                "eval`"
            )
        with np.load(folder / "candidates.npz") as arrays:
            keys, names = arrays["pair_keys"].tolist(), arrays["estimators"].tolist()
            folds, X, R, t = arrays["folds"], arrays["X"], arrays["R"], arrays["t"]
        models = {
            int(k): GeometricModel.load(folder / f"fold{int(k)}.json") for k in manifest["folds"]
        }
        rows = {(str(k), str(e)): i for i, (k, e) in enumerate(zip(keys, names, strict=True))}
        return cls(models, rows, folds, X, R, t)

    def route_predictions(
        self,
        pair_keys: Sequence[str],
        estimators: Sequence[str],
        routes: np.ndarray,
        ok: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray]:
        """(P, N) predicted e_R, e_t of the candidate at each step of each pair's route.

        Step k's candidate has as peers the working candidates at steps < k, exactly as the
        agent's verifier sees them. Failed candidates (``ok`` False) get +inf, as a policy
        never accepts them.

        Args:
            pair_keys: (P,) ``dataset/pair_id``.
            estimators: (N,) estimator names, the column order of ``routes`` and ``ok``.
            routes: (P, N) estimator indices in execution order.
            ok: (P, N) whether each estimator returned a pose (estimator order).

        Raises:
            ReplayRowMissingError: a working candidate has no replay row (the replay comes
                from other tables than the evaluation).
        """
        n_pairs, n_steps = routes.shape
        pred_R = np.full((n_pairs, n_steps), np.inf)
        pred_t = np.full((n_pairs, n_steps), np.inf)
        batches: dict[int, tuple[list[tuple[int, int]], list[np.ndarray]]] = {}
        for p, key in enumerate(pair_keys):
            peers: list[tuple[np.ndarray, np.ndarray]] = []
            for step in range(n_steps):
                e = int(routes[p, step])
                if not ok[p, e]:
                    continue
                name = estimators[e]
                if (key, name) not in self.rows:
                    raise ReplayRowMissingError(
                        f"no verifier replay row for {key} / {name}: rerun `poseagent verify "
                        "eval` on the same tables"
                    )
                row = self.rows[(key, name)]
                features = with_peers(self.X[row], self.R[row], self.t[row], peers)
                cells, xs = batches.setdefault(int(self.folds[row]), ([], []))
                cells.append((p, step))
                xs.append(features)
                peers.append((self.R[row], self.t[row]))
        for fold, (cells, xs) in batches.items():
            e_R, e_t = self.models[fold].predict(np.stack(xs))
            where = tuple(np.array(cells).T)
            pred_R[where], pred_t[where] = e_R, e_t
        return pred_R, pred_t
