"""docs/equations.md tells the truth about where each thesis equation is computed.

Each row of the table in ``docs/equations.md`` names a thesis equation ``(N.M)``, a file and
a function (``func`` or ``Class.method``). The checks:

- the file exists, the function is defined in it (found with :mod:`ast`), and the number
  appears as ``(N.M)`` inside that function's source;
- every ``(N.M)`` cited in a comment or a docstring of ``autopilot/``, ``vehicle_sim/``,
  ``comms/`` and ``fleet/`` is a row of the table, or one of :data:`REFERENCE_ONLY`;
- no range citation (``(6.40-6.48)``, ``(5.1)-(5.41)``, ``4.12-4.13``) is left in a comment
  or docstring: each equation is cited by its own number where it is computed.

The convention the checks keep (docs/equations.md says it too): ``(N.M)`` in code cites an
equation computed there; a mention for context only is written ``eq. N.M`` or ``N.M``
without parentheses. Every failure message names the row or the file and line to fix.
"""
from __future__ import annotations

import ast
import io
import re
import tokenize
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TABLE = ROOT / "docs" / "equations.md"
PACKAGES = ("autopilot", "vehicle_sim", "comms", "fleet")

#: ``(N.M)`` numbers cited in code that are not computed there. Keep it short and say why.
REFERENCE_ONLY: dict[str, str] = {}

#: A table row: ``| (N.M) | what | `file` | `function` | note |``.
_ROW = re.compile(r"^\|\s*\((\d+\.\d+)\)\s*\|([^|]*)\|\s*`([^`|]+)`\s*\|\s*`([^`|]+)`\s*\|([^|]*)\|\s*$")
#: A citation as the table and the code write it.
_CITE = re.compile(r"\(([3-6]\.\d{1,2})\)")
#: A range of equation numbers: 6.40-6.48, (5.1)-(5.41), 5.37 - 5.40 (hyphen, en or em dash).
_RANGE = re.compile(r"(?<![\w.])\(?[3-6]\.\d{1,2}\)?\s*[-\u2013\u2014]\s*\(?[3-6]\.\d{1,2}(?![\d.])")


@dataclass(frozen=True)
class Row:
    number: str
    what: str
    file: str
    function: str
    note: str
    line: int       # line of the row in the table, for messages


def parse_table(text: str) -> list[Row]:
    """The rows of the equation table (lines that do not look like a row are ignored;
    a line that starts with ``| (`` but does not parse raises, naming the line)."""
    rows = []
    for k, line in enumerate(text.splitlines(), 1):
        m = _ROW.match(line.strip())
        if m:
            n, what, file, func, note = m.groups()
            rows.append(Row(n, what.strip(), file.strip(), func.strip(), note.strip(), k))
        elif line.strip().startswith("| ("):
            raise ValueError(f"docs/equations.md:{k}: a row must read "
                             f"'| (N.M) | what | `file` | `function` | note |', got {line!r}")
    return rows


def find_function(tree: ast.Module, qualname: str) -> ast.AST | None:
    """The ``def`` or ``class`` named by ``qualname`` (``f``, ``C``, ``C.m``) in ``tree``."""
    scope: list[ast.stmt] = tree.body
    node = None
    for part in qualname.split("."):
        node = next((n for n in scope if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef,
                                                         ast.ClassDef)) and n.name == part),
                    None)
        if node is None:
            return None
        scope = node.body
    return node


def check_rows(rows: list[Row], root: Path = ROOT) -> list[str]:
    """One message per wrong row: missing file, missing function, number not cited in it."""
    errors = []
    trees: dict[str, tuple[ast.Module, list[str]] | None] = {}
    for r in rows:
        where = f"docs/equations.md:{r.line} row ({r.number}) `{r.file}` `{r.function}`"
        if r.file not in trees:
            p = root / r.file
            if p.is_file():
                src = p.read_text(encoding="utf-8")
                trees[r.file] = (ast.parse(src), src.splitlines())
            else:
                trees[r.file] = None
        if trees[r.file] is None:
            errors.append(f"{where}: file {r.file} does not exist")
            continue
        tree, lines = trees[r.file]
        node = find_function(tree, r.function)
        if node is None:
            errors.append(f"{where}: no def or class {r.function} in {r.file}")
            continue
        source = "\n".join(lines[node.lineno - 1:node.end_lineno])
        if f"({r.number})" not in source:
            errors.append(f"{where}: '({r.number})' is not cited inside {r.function} "
                          f"({r.file}:{node.lineno}-{node.end_lineno}); add '# ({r.number})' "
                          f"at the line that computes it")
    return errors


def comments_and_docstrings(src: str) -> list[tuple[int, str]]:
    """``(line, text)`` of every comment and every docstring (statement-level string) line."""
    out = []
    for tok in tokenize.generate_tokens(io.StringIO(src).readline):
        if tok.type == tokenize.COMMENT:
            out.append((tok.start[0], tok.string))
    for node in ast.walk(ast.parse(src)):
        if (isinstance(node, ast.Expr) and isinstance(node.value, ast.Constant)
                and isinstance(node.value.value, str)):
            for k, line in enumerate(node.value.value.splitlines()):
                out.append((node.lineno + k, line))
    return sorted(out)


def package_files(root: Path = ROOT) -> list[Path]:
    return sorted(p for pkg in PACKAGES for p in (root / pkg).rglob("*.py"))


def check_citations(files: list[Path], numbers: set[str], root: Path = ROOT) -> list[str]:
    """One message per ``(N.M)`` cited in code but neither in the table nor reference-only."""
    errors = []
    for p in files:
        for line, text in comments_and_docstrings(p.read_text(encoding="utf-8")):
            for n in _CITE.findall(text):
                if n not in numbers and n not in REFERENCE_ONLY:
                    errors.append(f"{p.relative_to(root)}:{line}: cites ({n}), which is not a "
                                  f"row of docs/equations.md (computed here? add the row; "
                                  f"context only? write 'eq. {n}')")
    return errors


def check_ranges(files: list[Path], root: Path = ROOT) -> list[str]:
    """One message per range citation left in a comment or docstring."""
    errors = []
    for p in files:
        for line, text in comments_and_docstrings(p.read_text(encoding="utf-8")):
            for m in _RANGE.finditer(text):
                errors.append(f"{p.relative_to(root)}:{line}: range citation {m.group(0)!r}; "
                              f"cite each equation by its own number where it is computed")
    return errors


# --------------------------------------------------------------------------------------


def _rows() -> list[Row]:
    return parse_table(TABLE.read_text(encoding="utf-8"))


def test_table_has_the_thesis_laws():
    rows = _rows()
    numbers = {r.number for r in rows}
    # one law of each chapter the code implements, as a floor against an emptied table
    for n in ("3.17", "4.4", "4.13", "4.28", "4.40", "5.10", "5.16", "5.22", "5.56", "6.11",
              "6.15", "6.33", "6.47", "6.48"):
        assert n in numbers, f"docs/equations.md has no row for ({n})"
    assert len(rows) >= 90, len(rows)


def test_every_row_points_at_a_function_that_cites_it():
    errors = check_rows(_rows())
    assert not errors, "\n".join(errors)


def test_every_cited_number_is_in_the_table():
    errors = check_citations(package_files(), {r.number for r in _rows()})
    assert not errors, "\n".join(errors)


def test_no_range_citation_is_left():
    errors = check_ranges(package_files())
    assert not errors, "\n".join(errors)


def test_reference_only_numbers_are_not_rows():
    both = set(REFERENCE_ONLY) & {r.number for r in _rows()}
    assert not both, f"in the table and in REFERENCE_ONLY: {sorted(both)}"


# --- the checker itself ---------------------------------------------------------------


_SYNTHETIC_SRC = '''\
"""Module doc citing (4.8) and, for context, eq. 4.27."""


def approach(ye):
    """Approach angle."""
    # (4.8)
    return -ye


class Law:
    def step(self, x):
        """No citation here."""
        return x  # see 6.40-6.48
'''


def test_checker_reports_wrong_rows(tmp_path):
    (tmp_path / "pkg").mkdir()
    (tmp_path / "pkg" / "m.py").write_text(_SYNTHETIC_SRC, encoding="utf-8")
    table = "\n".join([
        "| Eq. | What | File | Function | Note |",
        "|---|---|---|---|---|",
        "| (4.8) | approach angle | `pkg/m.py` | `approach` | |",
        "| (4.9) | yaw rate | `pkg/m.py` | `Law.step` | |",
        "| (4.10) | virtual target | `pkg/m.py` | `Law.missing` | |",
        "| (4.11) | surge | `pkg/nofile.py` | `f` | |",
    ])
    rows = parse_table(table)
    assert [(r.number, r.line) for r in rows] == [("4.8", 3), ("4.9", 4), ("4.10", 5),
                                                   ("4.11", 6)]
    errors = check_rows(rows, tmp_path)
    assert errors == [
        "docs/equations.md:4 row (4.9) `pkg/m.py` `Law.step`: '(4.9)' is not cited inside "
        "Law.step (pkg/m.py:11-13); add '# (4.9)' at the line that computes it",
        "docs/equations.md:5 row (4.10) `pkg/m.py` `Law.missing`: no def or class "
        "Law.missing in pkg/m.py",
        "docs/equations.md:6 row (4.11) `pkg/nofile.py` `f`: file pkg/nofile.py does not exist",
    ]


def test_checker_reports_unlisted_citations_and_ranges(tmp_path):
    (tmp_path / "pkg").mkdir()
    f = tmp_path / "pkg" / "m.py"
    f.write_text(_SYNTHETIC_SRC, encoding="utf-8")
    # (4.8) is cited in the module doc and the comment; with no row, both are reported
    assert check_citations([f], set(), tmp_path) == [
        "pkg/m.py:1: cites (4.8), which is not a row of docs/equations.md (computed here? "
        "add the row; context only? write 'eq. 4.8')",
        "pkg/m.py:6: cites (4.8), which is not a row of docs/equations.md (computed here? "
        "add the row; context only? write 'eq. 4.8')",
    ]
    assert check_citations([f], {"4.8"}, tmp_path) == []
    assert check_ranges([f], tmp_path) == [
        "pkg/m.py:13: range citation '6.40-6.48'; cite each equation by its own number "
        "where it is computed",
    ]
    for text in ("(5.1)-(5.41)", "(6.40 - 6.48)", "5.37\u20135.40"):
        assert _RANGE.search(text), text
    for text in ("(0.5, 1.0)", "(6.4 m with Table 4.2)", "u in [1, 2]", "(4.8), (4.22)"):
        assert not _RANGE.search(text), text


def test_a_malformed_row_is_named():
    try:
        parse_table("| (4.8) | approach angle | guidance.py | approach_angle |\n")
    except ValueError as e:
        assert str(e).startswith("docs/equations.md:1: a row must read"), str(e)
    else:
        raise AssertionError("a malformed row was accepted")
