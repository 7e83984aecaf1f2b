"""A polyline course's CSV file: the points of the reference line.

A header row naming at least the columns ``x_m`` and ``y_m`` (others are ignored), then one
point per row (blank rows are skipped); the numbers are read by the project's one loader's
rules (:func:`.yamlfile.number_in_text`: ``1e3`` and ``1_000`` are numbers, NaN
and infinities are refused). At least two distinct points.
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path
from typing import IO, Any

from ..course.validation import CourseError
from ..files import file_text
from ..values import Description
from .yamlfile import number_in_text


def _open(path: Path) -> IO[str]:
    try:
        return io.StringIO(file_text(path), newline="")
    except FileNotFoundError:
        raise CourseError(path, "", problem="file not found") from None
    except UnicodeDecodeError as e:
        raise CourseError(path, "", problem=f"not UTF-8 text ({e.reason})") from None
    except OSError as e:
        raise CourseError(path, "", problem=f"cannot read file ({e.strerror})") from None


def _blank(row: list[str]) -> bool:
    return not any(c.strip() for c in row)


def _header(rows: Any, file: str) -> tuple[int, int]:
    """The indexes of the x_m and y_m columns, from the first row of the csv reader ``rows``
    that is not blank."""
    for row in rows:
        if not _blank(row):
            header = [c.strip() for c in row]
            if "x_m" not in header or "y_m" not in header:
                raise CourseError(file, f"line {rows.line_num} (header)", "columns x_m and y_m", ",".join(header))
            return header.index("x_m"), header.index("y_m")
    raise CourseError(file, "", "a header row with columns x_m,y_m", Description("an empty file"))


def _cell(row: list[str], index: int, column: str, line: int, file: str) -> float:
    key = f"line {line}, column {column}"
    if index >= len(row):
        raise CourseError(file, key, "a number", Description("a missing value"))
    return number_in_text(row[index], file, key, CourseError)


def _distinct_points(xs: list[float], ys: list[float]) -> int:
    """How many points remain once consecutive duplicates (closer than 1 um) are dropped."""
    return sum(1 for i in range(len(xs))
               if i == 0 or math.hypot(xs[i] - xs[i - 1], ys[i] - ys[i - 1]) >= 1e-6)


def read_polyline_csv(path: str | Path) -> tuple[list[float], list[float]]:
    """The x and y coordinates (m) of a polyline CSV file; :class:`CourseError` for every problem."""
    path = Path(path)
    file = str(path)
    xs: list[float] = []
    ys: list[float] = []
    with _open(path) as fh:
        rows = csv.reader(fh)
        ix, iy = _header(rows, file)
        for row in rows:
            if not _blank(row):
                xs.append(_cell(row, ix, "x_m", rows.line_num, file))
                ys.append(_cell(row, iy, "y_m", rows.line_num, file))
    distinct = _distinct_points(xs, ys)
    if distinct < 2:
        raise CourseError(file, "", "at least 2 distinct points", distinct)
    return xs, ys
