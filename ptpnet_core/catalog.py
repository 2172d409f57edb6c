"""Which shoes exist and how to get one by name.

A shoe is named three ways: a generated instance ``<family>_<seed>`` (``pump_003``; a varied one,
for training, ``<family>_v<seed>``, ``pump_v003``, see ``shoegen.make_shoe``), the folder
name of a real scan under ``paths.scans_dir()`` (``11pro_SL_TRX_FG``), or a path to any
shoe-model folder. Generated shoes are made on demand from their seed; nothing is stored.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import NamedTuple

from ptpnet_core.errors import ShoeFormatError
from ptpnet_core.paths import scans_dir
from ptpnet_core.shoe import Shoe

GENERATED_FAMILIES = ("oxford", "high_heel", "pump", "sneaker", "boot", "loafer")
_GENERATED = re.compile(rf"^({'|'.join(GENERATED_FAMILIES)})_(v?)(\d{{1,6}})$")

# The paper's four named shoes (Experiments 1 and 2): one canonical instance per family.
PAPER_SHOES = ("oxford_000", "high_heel_000", "pump_000", "sneaker_000")


class GeneratedName(NamedTuple):
    family: str
    seed: int
    varied: bool = False


def generated_name(family: str, seed: int, varied: bool = False) -> str:
    return f"{family}_{'v' if varied else ''}{seed:03d}"


def parse_generated_name(name: str) -> GeneratedName | None:
    """``(family, seed, varied)`` for a generated shoe's name, else None."""
    match = _GENERATED.match(name)
    if not match:
        return None
    return GeneratedName(match.group(1), int(match.group(3)), bool(match.group(2)))


def scan_names() -> list[str]:
    """Folder names of the real scans available on this machine (sorted)."""
    root = scans_dir()
    if root is None:
        return []
    return sorted(p.name for p in root.iterdir() if (p / "shoe.yaml").is_file())


def resolve_shoe(name: str) -> Shoe:
    """Load or generate the shoe called ``name`` (generated name, scan name or folder path).

    :raises ShoeFormatError: if nothing by that name exists, listing what does.
    """
    parsed = parse_generated_name(name)
    if parsed is not None:
        from ptpnet_core.shoegen import make_shoe

        return make_shoe(*parsed)
    from ptpnet_core.shoe_io import load_shoe

    path = Path(name)
    if (path / "shoe.yaml").is_file():
        return load_shoe(path)
    if name in scan_names():
        return load_shoe(scans_dir() / name)
    scans = ", ".join(scan_names()) or "none found"
    raise ShoeFormatError(
        f"no shoe named {name!r}: use <family>_<seed> (or <family>_v<seed>) with family in "
        f"{', '.join(GENERATED_FAMILIES)} (e.g. pump_003), a scan ({scans}), "
        "or a path to a shoe-model folder")


def list_shoes(seeds_per_family: int) -> list[dict]:
    """Catalogue entries ``{name, family, source}``: the first seeds of every generated family,
    then the real scans."""
    rows = [{"name": generated_name(f, s), "family": f, "source": "generated"}
            for f in GENERATED_FAMILIES for s in range(seeds_per_family)]
    rows += [{"name": n, "family": "scan", "source": "scan"} for n in scan_names()]
    return rows
