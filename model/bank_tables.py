"""The bundle's files of what was measured for each text of its text bank (contacts, turns, heights): one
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


def save_per_person(path, name: str, per_text: list[tuple], values: str, columns: tuple[str, ...]) -> None:
    """Per text, things of one person each (a `person` and a tuple `values` of numbers: a turn's headings,
    a height's shares) as the table `name`, a row a thing: text, person, values."""
    rows = [(i, item.person, *getattr(item, values)) for i, items in enumerate(per_text) for item in items]
    save_table(path, name, rows, columns, len(per_text))


def load_per_person(path, name: str, columns: tuple[str, ...], texts: int, make) -> list[tuple]:
    """save_per_person read back for a bank of `texts` texts, each row as make(person, values)."""
    per_text: list[list] = [[] for _ in range(texts)]
    for row in load_table(path, name, columns, texts):
        per_text[int(row[0])].append(make(int(row[1]), tuple(float(v) for v in row[2:])))
    return [tuple(items) for items in per_text]
