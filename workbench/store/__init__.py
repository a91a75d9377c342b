"""The workspace's embedded SQLite store: datasets, objects (geometry files kept under their content hash), raw
pull-off attempts, C_combined per (object, gripper) and the assessments on record.

    schema.py        ordered migrations (never edit a released one; append) and `migrate`
    transactions.py  the connection: WAL, `transaction()` (savepoints when nested), geometry files written with
                     the rows that refer to them, `DatabaseDamaged`
    database.py      `Store`: every query, the one place with SQL
    records.py       what comes out: frozen dataclasses (`Dataset`, `Object`, `Attempt`, `Result`, `Assessment`,
                     `MethodAnswer`), each with the `to_dict()` the CLI's JSON writes

The store only stores: the Eq. 1 fit is `workbench.results.fit_c_combined(dp, force, a_tmax_mm2)`, and each fit
keeps the A_tmax it was made with, so refitting after a deletion needs no gripper file.
"""

from .database import PAPER_DATASET, SPLITS, Store
from .records import Assessment, Attempt, Dataset, MethodAnswer, Object, Result
from .schema import MIGRATIONS, SCHEMA_VERSION
from .transactions import DB_NAME, DatabaseDamaged, damaged_message, default_operator

__all__ = ["Assessment", "Attempt", "DB_NAME", "Dataset", "DatabaseDamaged", "MIGRATIONS", "MethodAnswer", "Object",
           "PAPER_DATASET", "Result", "SCHEMA_VERSION", "SPLITS", "Store", "damaged_message", "default_operator",
           "open_store"]


def open_store(path=None) -> Store:
    return Store(path)
