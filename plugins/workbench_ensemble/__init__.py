"""An ensemble of the analytical contact score, CPD similarity and permeability (issue 7), fitted on the training
set by stacking: each base method's out-of-fold predictions (K-fold inside the training set, so no base ever
predicts an object it was fitted on) and the porous-area permeability are the features of a small ridge
regression on C_combined. The bases are found by their registered names, never imported.
"""

from __future__ import annotations

import numpy as np

from workbench.atomic import write_text
from workbench.errors import MethodError
from workbench.grid import GridParams
from workbench.hookspecs import hookimpl
from workbench.methods import SUMMARY, Method

BASE_GRID = "_base"  # the default grid, for the permeability feature


class Ensemble(Method):
    name = "ensemble"
    order = 90  # combines other methods
    description = "Stacked acs + cpd + porous permeability, weights fitted by inner cross-validation"
    needs_training = True
    stores_state = True  # the weights; the bases' states come from the core (their own calibration or fit)

    @classmethod
    def default_params(cls) -> dict:
        # ridge: the candidate penalties (on standardised features); the one with the least leave-one-out error
        # over the stacking rows is chosen inside `fit`
        return {"base": ["acs", "cpd"], "folds": 5, "ridge": [0.001, 0.01, 0.1, 1.0, 10.0], "base_fast": False}

    @classmethod
    def fast_params(cls) -> dict:
        return {"folds": 3, "base_fast": True}

    def _bases(self) -> dict:
        """The base methods, their fits through the core's fit cache: a leave-one-out fold of `validate` fits
        acs on the very sets (each fold, and each of its inner folds) that the stacking here fits it on."""
        from workbench import fits_cache
        from workbench.plugins import get_manager

        registered = get_manager().methods()
        missing = [n for n in self.params["base"] if n not in registered]
        if missing:
            raise MethodError(f"ensemble: base method(s) not registered: {', '.join(missing)}")
        out = {}
        for n in self.params["base"]:
            cls = registered[n]
            kw = cls.fast_params() if self.params["base_fast"] else {}
            out[n] = fits_cache.caching(cls(**kw))
        return out

    def grid_requests(self, gripper, state):
        bases = self._bases()
        states = self._states(bases, state or {}, gripper) if state else {}
        params = {n: m.grid_params(gripper, states.get(n)) for n, m in bases.items()}
        params[BASE_GRID] = GridParams()
        return params

    @staticmethod
    def _features(c_by_base: list, s_porous: float) -> np.ndarray:
        return np.array([*c_by_base, s_porous, 1.0], float)

    def _raw(self, bases, states, grids, gripper) -> list:
        from workbench import assess

        # inside an assessment the bases answered on these grids already (assess.raw_answer), else they predict
        return [assess.raw_answer(bases[n], grids[n], gripper, states[n]).c_combined or 0.0 for n in bases]

    def storable(self, state: dict) -> dict:
        return {k: v for k, v in state.items() if k not in ("states", "report", "cv_objects")}

    def _states(self, bases, state, gripper) -> dict:
        """The bases' states: fitted with the weights (validation), else the core's (stored or fitted)."""
        if state.get("states"):
            return state["states"]
        from workbench import assess

        return {n: assess.state_for(m, gripper) for n, m in bases.items()}

    def _cache_path(self, training, gripper):
        import hashlib
        import json

        from workbench import workspace

        key = hashlib.sha256(json.dumps([training.fingerprint(), self.get_params(), gripper.name,
                                         gripper.a_tmax_mm2, gripper.diameter_mm], sort_keys=True).encode())
        return workspace.subdir("cache/ensemble") / f"{key.hexdigest()[:24]}.json"

    def fit(self, training, gripper, progress=None) -> dict:
        """Stacking weights from K-fold out-of-fold base predictions; the bases refitted on all of `training`.
        The weights are cached on disk by the training set's fingerprint (its objects and values), so a
        leave-one-out fold, a different set, never reuses another's."""
        import json

        if len(training) < 4:
            raise MethodError(f"ensemble: needs at least 4 training objects (got {len(training)})")
        bases = self._bases()
        path = self._cache_path(training, gripper)
        if path.exists():
            cached = json.loads(path.read_text())
        else:
            cached = self._stack(bases, training, gripper, progress)
            write_text(path, json.dumps(cached))
        states = {n: m.fit(training, gripper) for n, m in bases.items()}
        return {**cached, "states": states}

    def _stack(self, bases, training, gripper, progress) -> dict:
        from workbench import intervals

        X, y, names = [], [], []
        pairs = intervals.folds(training, int(self.params["folds"]))
        for k, (fit_on, held) in enumerate(pairs):
            states = {n: m.fit(fit_on, gripper) for n, m in bases.items()}
            for obj in held:
                grids = {n: obj.grid(m.grid_params(gripper, states[n])) for n, m in bases.items()}
                s_por = obj.grid(GridParams()).s_a_permeability(gripper.porous_diameter_mm)
                X.append(self._features(self._raw(bases, states, grids, gripper), s_por))
                y.append(obj.c_combined)
                names.append(obj.name)
            if progress:
                progress(k + 1, len(pairs) + 1, "ensemble folds")
        X, y = np.array(X), np.array(y)
        w, lam = _ridge_loo(X, y, self.params["ridge"])
        cv_pred = np.clip(X @ w, 0, 1)
        if progress:
            progress(len(pairs) + 1, len(pairs) + 1, "ensemble weights")
        return {"weights": w.tolist(), "ridge": lam, "features": [*bases, "s_a_permeability_porous", "intercept"],
                "cv_residuals": (cv_pred - y).tolist(), "cv_objects": names}

    def predict(self, grids, gripper, state, dp_bar=None):
        if not state or "weights" not in state:
            raise MethodError("ensemble: not fitted")
        bases = self._bases()
        raw = self._raw(bases, self._states(bases, state, gripper), grids, gripper)
        s_por = grids[BASE_GRID].s_a_permeability(gripper.porous_diameter_mm)
        c = float(self._features(raw, s_por) @ np.asarray(state["weights"]))
        details = {"weights": dict(zip(state["features"], state["weights"])),
                   "base_c": dict(zip(bases, raw)), "s_a_permeability_porous": s_por,
                   SUMMARY: " ".join(f"{n}={v:.2f}" for n, v in zip(bases, raw))}
        return self.answer(c, gripper, dp_bar, details)


def _ridge_loo(X: np.ndarray, y: np.ndarray, penalties) -> tuple[np.ndarray, float]:
    """Ridge on standardised features (the intercept unpenalised), the penalty chosen by leave-one-out over the
    rows; returns the weights in the original feature units and the chosen penalty."""
    feats = X[:, :-1]
    mu, sd = feats.mean(axis=0), feats.std(axis=0)
    sd = np.where(sd > 1e-12, sd, 1.0)
    Z = np.column_stack([(feats - mu) / sd, np.ones(len(X))])
    penalties = [float(p) for p in (penalties if isinstance(penalties, (list, tuple)) else [penalties])]

    def solve(Zf, yf, lam):
        reg = np.eye(Z.shape[1]) * lam
        reg[-1, -1] = 0.0
        return np.linalg.solve(Zf.T @ Zf + reg, Zf.T @ yf)

    best = None
    for lam in penalties:
        err = [float(Z[i] @ solve(np.delete(Z, i, 0), np.delete(y, i), lam) - y[i]) for i in range(len(y))]
        score = float(np.mean(np.square(err)))
        if best is None or score < best[0] - 1e-15:
            best = (score, lam)
    lam = best[1]
    beta = solve(Z, y, lam)
    w = np.append(beta[:-1] / sd, beta[-1] - float(np.sum(beta[:-1] * mu / sd)))
    return w, lam


@hookimpl
def workbench_register_methods(register):
    register(Ensemble)
