"""The bundle's files of what was measured for each text of its text bank (contacts, turns): one
float32 table a file, a row per measured thing, its first column the index of its text in the bank, and
the bank's size, so that a file written for another bank is refused (numpy only)."""

from __future__ import annotations

import numpy as np


def save_table(path, name: str, rows: list[tuple], columns: tuple[str, ...], texts: int) -> None:
    """`rows` (each one value a column of `columns`) as the table `name` of a bank of `texts` texts."""
    table = np.array(rows, dtype=np.float32).reshape(-1, len(columns))
    np.savez(path, **{name: table}, texts=np.int64(texts))


def load_table(path, name: str, columns: tuple[str, ...], texts: int, remedy: str = "") -> np.ndarray:
    """save_table's table read back (float64) for a bank of `texts` texts; refuses a file written for
    another bank, or with other columns (`remedy`: how to write it again)."""
    with np.load(path, allow_pickle=False) as stored:
        if int(stored["texts"]) != texts:
            raise ValueError(f"{path} holds the {name} of {int(stored['texts'])} texts, the bank has {texts}")
        table = stored[name]
    if table.shape[1] != len(columns):
        raise ValueError(
            f"{path} has {table.shape[1]} columns, not the {len(columns)} of {', '.join(columns)}" + remedy
        )
    return np.asarray(table, dtype=np.float64)
