"""Learning from pulls: how many results the gripper's stored fit has not seen, and a refit of every calibrated
method and its intervals from the store (what `workbench calibrate --all` does), with leave-one-out before and
after.

"The last fit" is known from what every calibration stores (`workbench.calibrate.calibrate` adds what a method
does not): `calibrated_at`, the fingerprint of the training set it was fitted on and each of its results'
digest (name and measured C). A result whose digest a calibration does not hold is new to it (a result changed
by a new pull included). A calibration stored without digests (by an older workbench) counts, when its
fingerprint differs from today's training set's, the results written after its `calibrated_at` instead.

Leave-one-out is `workbench validate`'s (everything fitted without the object predicted). Before: the decision
record stored with the gripper's interval (`validate --save-intervals`); after: measured again on today's
results for the methods the operator follows (the recommended one). Nothing is written until `accept`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from datetime import datetime, timezone

from .training import digest


@dataclass(frozen=True)
class NewResults:
    gripper: str
    n_new: int
    objects: tuple[str, ...] = ()  # the training objects whose result was written after the last fit
    last_fit: str | None = None  # the oldest calibration that has not seen today's training set (ISO, UTC)
    stale: tuple[str, ...] = ()  # the calibrated methods that have not seen it
    n_now: int = 0  # training objects with a result today


@dataclass(frozen=True)
class LooRecord:
    """One method's leave-one-out record: RMSE and decision counts on `n` objects."""

    method: str
    n: int
    rmse_n: float | None
    grasp: int
    test: int
    reject: int
    false_grasps: int
    coverage: float | None = None
    recommended: bool = False

    def summary(self) -> str:
        rmse = "–" if self.rmse_n is None else f"{self.rmse_n:.1f} N"
        cov = "" if self.coverage is None else f", cov {self.coverage:.0%}"
        return (f"({self.n}) RMSE {rmse}, g/t/r {self.grasp}/{self.test}/{self.reject}, "
                f"{self.false_grasps} false grasp{'' if self.false_grasps == 1 else 's'}{cov}")


@dataclass
class RefitOutcome:
    """What a refit computed (nothing written yet): every calibration and its K-fold interval
    (calibrate.RefitResult), and for `loo_methods` the leave-one-out result (`validate.validate`'s)."""

    gripper: str
    refits: list
    loo: dict | None
    before: dict = field(default_factory=dict)  # method -> LooRecord, from the stored record
    after: dict = field(default_factory=dict)  # method -> LooRecord, measured now
    seconds: float = 0.0


def _time(iso: str) -> datetime:
    t = datetime.fromisoformat(iso)
    return t if t.tzinfo else t.replace(tzinfo=timezone.utc)


def count_new(calibrations: dict, stamped: list[tuple], fingerprint: str, gripper: str = "") -> NewResults:
    """The results a gripper's calibrations have not seen. `calibrations`: the gripper's [methods.NAME] states;
    `stamped`: (object, when its result was last written, its `digest`) for today's training set;
    `fingerprint`: that set's. A calibration with `training_digests` knows exactly which results it saw (a
    result since changed by a new pull is new); one without knows its training set's fingerprint and when it
    was made: when the fingerprint differs, a result written after it is new."""
    dated = {n: s for n, s in calibrations.items() if isinstance(s, dict) and s.get("calibrated_at")}
    today = {dig for _, _, dig in stamped}

    def seen_all(st):  # digests say it exactly; without them, the fingerprint
        seen = st.get("training_digests")
        return today <= set(seen) if isinstance(seen, list) else st.get("training_fingerprint") == fingerprint

    stale = sorted(n for n, s in dated.items() if not seen_all(s))
    if not stale:
        return NewResults(gripper, 0, n_now=len(stamped))
    last = min(dated[n]["calibrated_at"] for n in stale)
    new = []
    for name, when, dig in stamped:
        for n in stale:
            seen = dated[n].get("training_digests")
            if (dig not in seen) if isinstance(seen, list) else \
                    (when is not None and _time(when) > _time(dated[n]["calibrated_at"])):
                new.append(name)
                break
    return NewResults(gripper, len(new), tuple(new), last, tuple(stale), len(stamped))


def new_results(gripper, dataset: str | None = None) -> NewResults:
    """`count_new` on the store's training set for the gripper (one geometry once, as every fit sees it)."""
    from .store import Store

    with Store() as st:
        train = st.training_objects(gripper, dataset)
        when = {(r.object, r.geometry_hash): r.updated for r in st.results(gripper=gripper.name, dataset=dataset)}
    stamped = [(o.name, when.get((o.name, o.geometry_hash)), digest(o.name, o.c_combined))
               for o in train]
    return count_new(gripper.methods, stamped, train.fingerprint(), gripper.name)


def stored_records(gripper, methods=None) -> dict:
    """Each method's leave-one-out record as the gripper stores it (`validate --save-intervals`)."""
    out = {}
    for name, iv in (gripper.intervals or {}).items():
        q = iv.get("quality") if isinstance(iv, dict) else None
        if (methods is None or name in methods) and isinstance(q, dict) and q.get("n"):
            out[name] = LooRecord(name, q["n"], q.get("loo_rmse_n"), q["grasp"], q["test"], q["reject"],
                                  q["false_grasps"], q.get("coverage"), bool(iv.get("recommended")))
    return out


def measured_records(loo: dict) -> dict:
    """Each method's leave-one-out record from a `validate.validate` result."""
    rec = (loo.get("recommended") or {}).get("method")
    out = {}
    for name, m in loo["methods"].items():
        d = m.get("decisions") or {}
        if m.get("error") or not d.get("n"):
            continue
        out[name] = LooRecord(name, d["n"], m.get("loo_rmse_n"), d["grasp"], d["test"], d["reject"],
                              d["false_grasps"], (m.get("intervals") or {}).get("coverage"), name == rec)
    return out


def loo_methods_for(gripper) -> list[str]:
    """Whose leave-one-out to measure again: the method whose decisions the operator follows; without one,
    every calibrated method."""
    from .decisions import recommended_method

    rec = recommended_method(gripper)
    return [rec] if rec else sorted(gripper.methods)


def refit(gripper, dataset: str | None = None, progress=None, loo_methods=None, fast: bool = False,
          folds: int = 5, level: float = 0.9) -> RefitOutcome:
    """Refit every calibrated method and its interval on today's results, and measure leave-one-out again
    for `loo_methods` (default `loo_methods_for`). Writes nothing; Ctrl-C or `Cancelled` from `progress`
    leaves the gripper as it was."""
    import time

    from . import calibrate, validate

    t0 = time.perf_counter()
    names = list(loo_methods) if loo_methods is not None else loo_methods_for(gripper)
    before = stored_records(gripper, names)
    n_steps = 2 if names else 1

    def phase(k, label):
        def step(d, t, msg=""):
            if progress:
                progress(k * 1000 + (1000 * d // t if t else 0), n_steps * 1000, f"{label} · {msg}")
        return step

    refits = calibrate.refit_all(gripper, dataset, progress=phase(0, "refit"), fast=fast, folds=folds,
                                 level=level)
    loo = None
    if names:
        loo = validate.validate(gripper, dataset, names, fast=fast, progress=phase(1, "leave-one-out"),
                                interval_folds=folds, level=level)
    return RefitOutcome(gripper.name, refits, loo, before, measured_records(loo) if loo else {},
                        time.perf_counter() - t0)


def accept(outcome: RefitOutcome, gripper=None):
    """Store the refitted calibrations with their intervals and, for the methods measured again, the
    leave-one-out interval and decision record (as `validate --save-intervals`), in one write; returns the path."""
    from . import calibrate, gripper as gripper_mod, validate

    if gripper is None or isinstance(gripper, str):
        gripper = gripper_mod.get(gripper or outcome.gripper)
    calibrate.apply_all(outcome.refits, gripper)
    if outcome.loo:
        level = outcome.loo["level"]
        gripper.intervals = validate.merge_intervals(gripper.intervals, validate.stored_intervals(outcome.loo, level),
                                                     outcome.loo.get("recommended"))
    return gripper_mod.save(gripper)
