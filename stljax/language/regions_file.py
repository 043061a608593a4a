"""Regions from a TOML file, for the ``--regions`` option of the command line.

One table per region under ``[regions]``, either a box or the paper's coordinate lists::

    [regions.goal]
    lower = [0.4, 0.3]
    upper = [0.8, 0.7]

    [regions.obstacle]
    xs = [-0.25, 0.15, 0.15, -0.25]
    ys = [-0.3, -0.3, 0.25, 0.25]

``vertices = [[x, y, ...], ...]`` (convex hull, any dimension) is accepted as well.
"""

from __future__ import annotations

import os
import tomllib
from pathlib import Path

from stljax.errors import RegionError
from stljax.errors import RegionsFileError
from stljax.language.regions import Polytope

__all__ = ["RegionsFileError", "read_regions"]

_FORMS = ({"lower", "upper"}, {"xs", "ys"}, {"vertices"})


def read_regions(path: str | os.PathLike) -> dict[str, Polytope]:
    """Read ``[regions.NAME]`` tables into polytopes named ``NAME``.

    Raises:
        RegionsFileError: unreadable file, TOML syntax error, unknown key or bad region.
    """
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise RegionsFileError(path, exc.strerror or str(exc)) from None
    except UnicodeDecodeError as exc:
        raise RegionsFileError(path, f"not a UTF-8 text file ({exc.reason})") from None
    except tomllib.TOMLDecodeError as exc:
        raise RegionsFileError(path, f"invalid TOML: {exc}") from None
    unknown = sorted(set(data) - {"regions"})
    if unknown:
        raise RegionsFileError(path, "unknown top-level key (expected [regions.NAME] tables)",
                               key=unknown[0])
    tables = data.get("regions", {})
    if not isinstance(tables, dict) or not tables:
        raise RegionsFileError(path, "no [regions.NAME] table", key="regions")
    regions = {}
    for name, table in tables.items():
        key = f"regions.{name}"
        if not isinstance(table, dict):
            raise RegionsFileError(path, "must be a table", key=key)
        keys = set(table)
        form = next((f for f in _FORMS if f == keys), None)
        if form is None:
            raise RegionsFileError(
                path,
                f"expected keys lower/upper, xs/ys or vertices, got {sorted(keys) or 'none'}",
                key=key,
            )
        try:
            if form == {"lower", "upper"}:
                region = Polytope.from_box(table["lower"], table["upper"], name=name)
            elif form == {"xs", "ys"}:
                region = Polytope.from_coordinate_lists(table["xs"], table["ys"], name=name)
            else:
                region = Polytope.from_vertices(table["vertices"], name=name)
        except (RegionError, TypeError, ValueError) as exc:
            raise RegionsFileError(path, str(exc), key=key) from None
        regions[name] = region
    return regions
