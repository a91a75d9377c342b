"""CPD similarity (paper 3.2, Eq. 7): C_combined from the training objects most similar to the part.

Each grid is cut to the gripper diameter, centred in x-y and its minimum height moved to 0; the part's cloud is
turned about z (12 start rotations) and registered onto each training object's cloud with rigid CPD (scale fixed to
1) and a short ICP polish; the similarity to an object is the best over the rotations, exp(-rms / length_mm) of the
symmetric nearest-neighbour residual after registration; the prediction is the similarity-weighted mean of
C_combined over the k most similar objects (Eq. 7). A cheap screening (10 mm CPD) picks the `candidates` objects
that are registered in full; pair residuals are cached on disk. See docs/methods.md (the cpd section) for the
score, the scale and the coarse-to-fine search.
"""

from __future__ import annotations


import numpy as np

from workbench.cache import grid_memo
from workbench.errors import MethodError
from workbench.grid import GridParams
from workbench.hookspecs import hookimpl
from workbench.methods import Method

from .clouds import CloudParams, cached_cloud, make_cloud
from .registration import CPDParams
from .pairs import Engine, similarity
from .selection import select_length

DEFAULT_LENGTH_MM = 5.0  # the similarity length when it is not chosen by leave-one-out (see docs/methods.md, cpd)


def _query_cloud(grid, params: CloudParams):
    """The part's cloud, made once per grid and settings: leave-one-out asks the same part again against the pool
    of each fold, and the cloud keeps its k-d trees."""
    memo = grid_memo(grid, "cpd-query")
    if params not in memo:
        memo[params] = make_cloud(grid, params)
    return memo[params]


class CPD(Method):
    name = "cpd"
    order = 10  # the paper's second method
    description = "CPD similarity to the training objects, weighted top-k (paper 3.2, Eq. 7)"
    needs_training = True
    stores_state = False  # the state is the training clouds: large, rebuilt from the cache in well under a second

    @classmethod
    def default_params(cls) -> dict:
        return {
            "k": 5,  # objects in Eq. 7 (paper: the five most similar)
            "n_rotations": 12,  # start rotations about z
            "length_mm": DEFAULT_LENGTH_MM,  # similarity = exp(-rms / length_mm); "loo": chosen in fit (selection.py)
            "candidates": 8,  # objects registered in full after the screening (all of them if >= pool size)
            "coarse_rotations": 2,  # start rotations registered at the coarse resolution per object
            "refine": False,  # CPD once more at refine_mm from the best coarse pose
            "coarse_mm": 5.0,
            "refine_mm": 3.0,
            "screen_mm": 10.0,
            "d_grid_mm": 1.0,  # the scoring grid
            "outlier_weight": 0.0,  # CPD w
            "workers": 2,  # registrations run at once (threads; rustcpd releases the GIL)
        }

    # ------------------------------------------------------------------ settings
    def grid_params(self, gripper=None, state=None) -> GridParams:
        return GridParams(d_grid_mm=float(self.params["d_grid_mm"]))

    def cloud_params(self, gripper) -> CloudParams:
        p = self.params
        return CloudParams(float(gripper.diameter_mm), float(p["coarse_mm"]), float(p["refine_mm"]),
                           float(p["screen_mm"]), int(p["n_rotations"]))

    def cpd_params(self) -> CPDParams:
        p = self.params
        return CPDParams(n_rotations=int(p["n_rotations"]), coarse_rotations=int(p["coarse_rotations"]),
                         outlier_weight=float(p["outlier_weight"]), refine=bool(p["refine"]))

    pair_cache = None  # a PairCache to use instead of the workspace's (benchmarks time an empty cache with it)

    @classmethod
    def fast_params(cls) -> dict:
        """For `workbench validate --fast`: a shorter shortlist and one start rotation per object."""
        return {"candidates": 6, "coarse_rotations": 1}

    def engine(self, gripper) -> Engine:
        return Engine(self.grid_params().key(), self.cloud_params(gripper), self.cpd_params(),
                      workers=int(self.params["workers"]), cache=self.pair_cache)

    # ------------------------------------------------------------------ fit / predict
    def fit(self, training, gripper, progress=None) -> dict:
        if not len(training):
            raise MethodError("cpd: the training set is empty")
        gp, cp = self.grid_params(), self.cloud_params(gripper)
        clouds = []
        for i, obj in enumerate(training):
            if progress:
                progress(i, len(training), f"cloud of {obj.name}")
            clouds.append(cached_cloud(obj, gp, cp))
        if progress:
            progress(len(training), len(training), "training clouds ready")
        names = [o.name for o in training]
        c = np.array([o.c_combined for o in training], float)
        state = {"names": names, "categories": [o.category for o in training], "c_combined": c,
                 "clouds": clouds, "gripper": gripper.name, "diameter_mm": float(gripper.diameter_mm)}
        length = self.params["length_mm"]
        if length == "loo":
            if len(training) > int(self.params["k"]):
                # the object-to-object residuals: registered once, then from the pair cache (a new object: one row)
                rms, _ = self.engine(gripper).matrix(clouds, progress)
                length, table = select_length(rms, c, int(self.params["k"]), names=names)
                state["length_selection"] = {"loo_rmse_c": table}
            else:  # too few objects to hold one out and still have k: the fixed default
                length = DEFAULT_LENGTH_MM
        state["length_mm"] = float(length)
        return state

    def neighbours(self, grid, gripper, state, progress=None) -> list[dict]:
        """Every registered training object with its similarity, most similar first (only the shortlist is
        registered; the others are not listed)."""
        if state is None or not state.get("clouds"):
            raise MethodError("cpd: needs a fitted state (training objects)")
        if float(state["diameter_mm"]) != float(gripper.diameter_mm):
            raise MethodError("cpd: the state was fitted for another gripper diameter")
        engine = self.engine(gripper)
        query = _query_cloud(grid, self.cloud_params(gripper))
        if len(query.points_mm) < 3:
            raise MethodError("cpd: the part has no surface inside the gripper disc")
        pool = state["clouds"]
        n_short = max(int(self.params["candidates"]), int(self.params["k"]))
        short = engine.shortlist(query, pool, n_short)
        scores = engine.scores(query, [pool[i] for i in short], progress)
        sims = similarity([s.rms_mm for s in scores], float(state.get("length_mm", DEFAULT_LENGTH_MM)))
        rows = []
        for i, s, sim in zip(short, scores, sims):
            rows.append({"object": state["names"][i], "category": state["categories"][i],
                         "similarity": float(sim), "rms_mm": float(s.rms_mm),
                         "c_combined": float(state["c_combined"][i]), "cached": s.cached})
        rows.sort(key=lambda r: (-r["similarity"], r["object"]))
        return rows

    def predict(self, grid, gripper, state, dp_bar=None):
        rows = self.neighbours(grid, gripper, state)
        top = rows[: int(self.params["k"])]
        s = np.array([r["similarity"] for r in top])
        if not s.sum() > 0:
            raise MethodError("cpd: no training object is similar at all (every residual infinite)")
        w = s / s.sum()  # A_rel_sim: shares of the summed similarity, adding up to 100 %
        c = np.array([r["c_combined"] for r in top])
        c_pred = float(w @ c)  # Eq. 7: C_combined,predicted = sum(A_rel_sim * C_combined,object)
        for r, wi in zip(top, w):
            r["weight"] = float(wi)
        details = {"neighbours": [{k: r[k] for k in ("object", "category", "similarity", "rms_mm", "c_combined",
                                                     "weight")} for r in top],
                   "top_object": top[0]["object"], "top_similarity": top[0]["similarity"],
                   "length_mm": float(state.get("length_mm", DEFAULT_LENGTH_MM)),
                   "c_range": [float(c.min()), float(c.max())],  # how far the k objects disagree
                   "registered": sum(not r["cached"] for r in rows), "shortlist": len(rows)}
        return self.answer(c_pred, gripper, dp_bar, details)


@hookimpl
def workbench_register_methods(register):
    register(CPD)


@hookimpl
def workbench_register_commands(cli):
    from .commands import similar, similarity_matrix

    cli.add_command(similar)
    cli.add_command(similarity_matrix)
