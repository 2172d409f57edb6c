"""Which shoes train and which test, split by instance as in the paper.

The paper trained on 34 of its 45 shoes and tested on shoes it never saw, among them its Oxford.
Here (all deterministic from the ``splits`` block of ``config/dataset.yaml``):

- ``train``: ``n_train`` generated shoes of the training families, dealt round-robin by seed
  (seed 0 of every family first, then seed 1, …), so the paper's named shoes of those families
  (``high_heel_000``, ``pump_000``, ``sneaker_000``) are always among them;
- ``held_out_instances``: ``n_held_out_instances`` more shoes of the training families, dealt
  the same way from ``held_out_first_seed`` on (the same families, shapes never trained on);
- ``held_out_family``: ``n_held_out_family`` shoes of the held-out family (``oxford``, with the
  paper's ``oxford_000``), a family absent from training altogether;
- ``scans``: the real scans of ``paths.scans_dir()`` when ``include_scans``, for evaluation.

Real scans are never in ``train``: ``make_splits`` refuses a split that would put one there (a
scan folder whose name looks like a generated shoe included).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass, fields

from ptpnet_core.catalog import GENERATED_FAMILIES, generated_name, parse_generated_name
from ptpnet_core.errors import ConfigError

SPLIT_NAMES = ("train", "held_out_instances", "held_out_family", "scans")
# Seeds are written with at least three digits and parsed with at most six.
_MAX_SEED = 999_999


@dataclass(frozen=True)
class SplitConfig:
    """How shoes are split (the ``splits`` block of ``config/dataset.yaml``).

    :param held_out_family: the generated family kept out of training.
    :param train_families: the families training shoes are drawn from.
    :param n_train: training shoes (the paper: 34).
    :param n_held_out_instances: test shoes of the training families.
    :param held_out_first_seed: first seed of those (above every training seed).
    :param n_held_out_family: test shoes of the held-out family (seeds 0, 1, …).
    :param n_train_varied: more training shoes, varied ones (``<family>_v<seed>``, beyond the
        paper: the training families' outlines with the opening and insole drawn from wider
        ranges, ``shoegen.make_shoe``), dealt like ``train`` from seed 0.
    :param include_scans: add the real scans as the evaluation-only ``scans`` split.
    :raises ConfigError: naming the bad field.
    """

    held_out_family: str = "oxford"
    train_families: tuple[str, ...] = ("high_heel", "pump", "sneaker", "boot", "loafer")
    n_train: int = 34
    n_held_out_instances: int = 8
    held_out_first_seed: int = 100
    n_held_out_family: int = 4
    n_train_varied: int = 0
    include_scans: bool = True

    def __post_init__(self) -> None:
        families = tuple(self.train_families) if isinstance(self.train_families, (list, tuple)) \
            else None
        if not families or any(f not in GENERATED_FAMILIES for f in families) \
                or len(set(families)) != len(families):
            raise ConfigError(f"splits.train_families must be distinct families out of "
                              f"{GENERATED_FAMILIES}, got {self.train_families!r}")
        object.__setattr__(self, "train_families", families)
        if self.held_out_family not in GENERATED_FAMILIES:
            raise ConfigError(f"splits.held_out_family must be one of {GENERATED_FAMILIES}, got "
                              f"{self.held_out_family!r}")
        if self.held_out_family in families:
            raise ConfigError(f"splits.held_out_family {self.held_out_family!r} is also among "
                              f"train_families {list(families)}; a held-out family must not train")
        for name, low in (("n_train", 1), ("n_held_out_instances", 0), ("n_held_out_family", 0),
                          ("held_out_first_seed", 0), ("n_train_varied", 0)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or not low <= value \
                    <= _MAX_SEED:
                raise ConfigError(f"splits.{name} must be an integer in [{low}, {_MAX_SEED}], "
                                  f"got {value!r}")
        top_train_seed = -(-self.n_train // len(families)) - 1
        if self.n_held_out_instances and self.held_out_first_seed <= top_train_seed:
            raise ConfigError(f"splits.held_out_first_seed ({self.held_out_first_seed}) must "
                              f"exceed the largest training seed ({top_train_seed}), or held-out "
                              "instances would be training shoes")
        if not isinstance(self.include_scans, bool):
            raise ConfigError(f"splits.include_scans must be true or false, got "
                              f"{self.include_scans!r}")

    @classmethod
    def from_dict(cls, data: dict | None) -> SplitConfig:
        """:raises ConfigError: on unknown keys or bad values."""
        if data is None:
            return cls()
        if not isinstance(data, dict):
            raise ConfigError(f"splits must be a mapping, got {type(data).__name__}")
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ConfigError(f"splits has unknown keys {unknown}; expected some of "
                              f"{sorted(known)}")
        return cls(**data)

    def to_dict(self) -> dict:
        data = asdict(self)
        data["train_families"] = list(self.train_families)
        return data


@dataclass(frozen=True)
class Splits:
    """Shoe names per split (see the module docstring), each tuple in a fixed order."""

    train: tuple[str, ...]
    held_out_instances: tuple[str, ...]
    held_out_family: tuple[str, ...]
    scans: tuple[str, ...]

    def to_dict(self) -> dict[str, list[str]]:
        return {name: list(getattr(self, name)) for name in SPLIT_NAMES}

    def items(self) -> list[tuple[str, str]]:
        """``(split, shoe)`` for every shoe, in split order."""
        return [(split, shoe) for split in SPLIT_NAMES for shoe in getattr(self, split)]


def _deal(families: Sequence[str], first_seed: int, count: int,
          varied: bool = False) -> list[str]:
    """``count`` names dealt round-robin over ``families``: every family's ``first_seed``, then
    every family's next seed, …"""
    return [generated_name(families[k % len(families)], first_seed + k // len(families), varied)
            for k in range(count)]


def make_splits(config: SplitConfig, scan_names: Sequence[str] | None = None) -> Splits:
    """The splits of ``config``.

    :param scan_names: the real scans (default ``catalog.scan_names()``).
    :raises ConfigError: if a real scan or a held-out-family shoe would train, or a shoe fell
        into two splits.
    """
    if scan_names is None:
        from ptpnet_core.catalog import scan_names as available_scans

        scan_names = available_scans()
    scans = tuple(sorted(scan_names))
    train = _deal(config.train_families, 0, config.n_train) \
        + _deal(config.train_families, 0, config.n_train_varied, varied=True)
    held_out = _deal(config.train_families, config.held_out_first_seed,
                     config.n_held_out_instances)
    family = [generated_name(config.held_out_family, s) for s in range(config.n_held_out_family)]
    splits = Splits(tuple(train), tuple(held_out), tuple(family),
                    scans if config.include_scans else ())
    check_splits(splits, scans)
    return splits


def check_splits(splits: Splits, scan_names: Sequence[str]) -> None:
    """The rules every split obeys: no real scan and no shoe of the held-out family in
    ``train`` (a held-out family is read off ``held_out_family``), no shoe in two splits.

    :raises ConfigError: naming the shoes that break a rule.
    """
    scans = set(scan_names)
    leaked = sorted(name for name in splits.train
                    if name in scans or parse_generated_name(name) is None)
    if leaked:
        raise ConfigError(f"real scans (or shoes that are not generated) {leaked} would be in "
                          "the training split; scans are for evaluation only")
    held_families = {parsed[0] for parsed in map(parse_generated_name, splits.held_out_family)
                     if parsed is not None}
    wrong = sorted(name for name in splits.train
                   if parse_generated_name(name)[0] in held_families)
    if wrong:
        raise ConfigError(f"training shoes {wrong} belong to the held-out family "
                          f"{sorted(held_families)}")
    seen: dict[str, str] = {}
    for split, name in splits.items():
        if name in seen:
            raise ConfigError(f"shoe {name} is in both {seen[name]} and {split}")
        seen[name] = split
