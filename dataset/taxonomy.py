"""The grasp taxonomy: an ordered list of grasp ids shared by every stage.

A ranking label stores grasp *indices*, so the order of this list is part of the data
format. Every file that stores indices (the labelling database, the Parquet dataset, a
checkpoint) also stores the taxonomy it used, and readers compare it with
:meth:`Taxonomy.check_same` before trusting the indices.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

DEFAULT_GRASPS: tuple[tuple[str, str], ...] = (
    ("open_palm", "Open Palm"),
    ("medium_wrap", "Medium Wrap"),
    ("power_sphere", "Power Sphere"),
    ("parallel_extension", "Parallel Extension"),
    ("palmar_pinch", "Palmar Pinch"),
)


def _normalise(name: str) -> str:
    return " ".join(name.strip().lower().replace("_", " ").replace("-", " ").split())


@dataclass(frozen=True)
class Taxonomy:
    """An ordered list of grasps; index i of a ranking means ``ids[i]``."""

    ids: tuple[str, ...]
    names: tuple[str, ...]
    _lookup: dict[str, int] = field(init=False, repr=False, compare=False, hash=False)

    def __post_init__(self) -> None:
        ids = tuple(self.ids)
        names = tuple(self.names)
        object.__setattr__(self, "ids", ids)
        object.__setattr__(self, "names", names)
        if len(ids) < 2:
            raise ValueError(f"a taxonomy needs at least 2 grasps, got {len(ids)}: {list(ids)}")
        if len(names) != len(ids):
            raise ValueError(
                f"taxonomy has {len(ids)} ids but {len(names)} display names; give one name per id"
            )
        lookup: dict[str, int] = {}
        for i, (gid, name) in enumerate(zip(ids, names, strict=True)):
            if not gid or not gid.replace("_", "").isalnum():
                raise ValueError(
                    f"grasp id {gid!r} must be non-empty letters, digits and underscores"
                )
            for key in {gid, _normalise(gid), _normalise(name)}:
                if key in lookup and lookup[key] != i:
                    raise ValueError(f"grasp {gid!r} / {name!r} clashes with another grasp")
                lookup[key] = i
        object.__setattr__(self, "_lookup", lookup)

    # -- construction -----------------------------------------------------------------
    @classmethod
    def default(cls) -> Taxonomy:
        return cls(tuple(g for g, _ in DEFAULT_GRASPS), tuple(n for _, n in DEFAULT_GRASPS))

    @classmethod
    def from_ids(cls, ids: Iterable[str], names: Iterable[str] | None = None) -> Taxonomy:
        ids = tuple(ids)
        if names is None:
            names = tuple(g.replace("_", " ").title() for g in ids)
        return cls(ids, tuple(names))

    @classmethod
    def from_dict(cls, d: dict) -> Taxonomy:
        """Inverse of :meth:`to_dict`; accepts ``{"grasps": [{"id":..,"name":..}, ...]}``."""
        try:
            grasps = d["grasps"]
            return cls(tuple(g["id"] for g in grasps), tuple(g.get("name", g["id"]) for g in grasps))
        except (KeyError, TypeError) as exc:
            raise ValueError(
                'a taxonomy must look like {"grasps": [{"id": "open_palm", "name": "Open Palm"}, ...]}'
            ) from exc

    @classmethod
    def load(cls, path: str | Path) -> Taxonomy:
        """Load a study's own list from JSON (``to_dict`` shape) or a text file, one id per line."""
        path = Path(path)
        text = path.read_text(encoding="utf-8")
        if path.suffix.lower() == ".json":
            return cls.from_dict(json.loads(text))
        ids = [line.strip() for line in text.splitlines() if line.strip() and not line.startswith("#")]
        return cls.from_ids(ids)

    def to_dict(self) -> dict:
        return {"grasps": [{"id": g, "name": n} for g, n in zip(self.ids, self.names, strict=True)]}

    # -- lookup -------------------------------------------------------------------------
    def __len__(self) -> int:
        return len(self.ids)

    def __iter__(self):
        return iter(self.ids)

    @property
    def n(self) -> int:
        return len(self.ids)

    def index(self, key: str | int) -> int:
        """Index of a grasp given its id, display name (any case/spacing) or index."""
        if isinstance(key, (int,)) and not isinstance(key, bool):
            if 0 <= key < self.n:
                return int(key)
            raise ValueError(f"grasp index {key} is out of range 0..{self.n - 1}")
        if isinstance(key, str):
            i = self._lookup.get(key, self._lookup.get(_normalise(key)))
            if i is not None:
                return i
        raise ValueError(f"unknown grasp {key!r}; known grasps: {', '.join(self.ids)}")

    def check_same(self, other: Taxonomy | Sequence[str], where: str = "the data") -> None:
        """Raise if ``other`` orders grasps differently: indices would silently mean other grasps."""
        other_ids = tuple(other.ids if isinstance(other, Taxonomy) else other)
        if other_ids != self.ids:
            raise ValueError(
                f"taxonomy mismatch: {where} uses {list(other_ids)} but this study uses "
                f"{list(self.ids)}; indices would name different grasps"
            )


DEFAULT_TAXONOMY = Taxonomy.default()
