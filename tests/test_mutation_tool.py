"""tools/mutation.py's draw: a fresh sample leaves out, by content, what kept sessions ran."""

from __future__ import annotations

import importlib.util
import sqlite3
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("mutation", ROOT / "tools" / "mutation.py")
mutation = importlib.util.module_from_spec(_spec)
sys.modules.setdefault("mutation", mutation)  # its dataclasses look their module up
_spec.loader.exec_module(mutation)

TARGET = mutation.Target("pkg/mod.py", "tests")
SOURCE = "def f(x):\n    y = x + 1\n    return y * 2\n"
# (row, column, operator) of the mutants cosmic-ray would list for SOURCE
MUTANTS = [(2, 8, "core/ReplaceBinaryOperator_Add_Sub"), (2, 12, "core/NumberReplacer"),
           (3, 11, "core/ReplaceBinaryOperator_Mul_Add"), (3, 15, "core/NumberReplacer")]


def _session(db: Path, mutants, ran=()) -> None:
    con = sqlite3.connect(db)
    con.execute("CREATE TABLE work_items (job_id VARCHAR PRIMARY KEY)")
    con.execute("CREATE TABLE mutation_specs (operator_name VARCHAR, occurrence INTEGER, "
                "start_pos_row INTEGER, start_pos_col INTEGER, end_pos_row INTEGER, "
                "end_pos_col INTEGER, job_id VARCHAR PRIMARY KEY)")
    con.execute("CREATE TABLE work_results (test_outcome VARCHAR, diff TEXT, "
                "job_id VARCHAR PRIMARY KEY)")
    for i, (row, col, op) in enumerate(mutants):
        con.execute("INSERT INTO work_items VALUES (?)", (f"j{i}",))
        con.execute("INSERT INTO mutation_specs VALUES (?, 0, ?, ?, ?, ?, ?)",
                    (op, row, col, row, col + 1, f"j{i}"))
        if i in ran:
            con.execute("INSERT INTO work_results VALUES ('KILLED', '', ?)", (f"j{i}",))
    con.commit()
    con.close()


def _left(db: Path) -> set[tuple[int, int, str]]:
    con = sqlite3.connect(db)
    rows = set(con.execute("SELECT start_pos_row, start_pos_col, operator_name "
                           "FROM mutation_specs"))
    con.close()
    return rows


def test_a_fresh_sample_leaves_out_what_a_kept_session_ran_after_the_file_moved(tmp_path):
    kept = tmp_path / "kept"
    (kept / "pkg").mkdir(parents=True)
    (kept / "pkg" / "mod.py").write_text(SOURCE)
    # the kept session ran the first two mutants; the third was drawn but never run
    _session(kept / "m.sqlite", MUTANTS[:3], ran=(0, 1))
    places = mutation.ran_before([kept], "m", TARGET)
    assert places == {("y = x + 1", 4, "core/ReplaceBinaryOperator_Add_Sub"),
                      ("y = x + 1", 8, "core/NumberReplacer")}
    # since then a line was added above and the function indented one level deeper
    moved = "import math\n" + SOURCE.replace("\n    ", "\n        ")
    shifted = [(r + 1, c + 4, op) for r, c, op in MUTANTS]
    _session(tmp_path / "new.sqlite", shifted)
    total = mutation._prune(tmp_path / "new.sqlite", moved, (), 4, 1, fresh_from=places)
    assert total == 4
    assert _left(tmp_path / "new.sqlite") == set(shifted[2:])


def test_a_sample_is_the_same_for_the_same_seed_and_source(tmp_path):
    draws = []
    for k in range(2):
        _session(tmp_path / f"{k}.sqlite", MUTANTS)
        mutation._prune(tmp_path / f"{k}.sqlite", SOURCE, (), 2, 7)
        draws.append(_left(tmp_path / f"{k}.sqlite"))
    assert draws[0] == draws[1] and len(draws[0]) == 2
