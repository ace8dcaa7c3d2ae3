"""The pack a study's rows run on (``hmpnm validate --set network.pack=random``): the
``[network]`` pack keys, applied to every case a row builds."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from .. import network as nw
from ..case import Case, apply_keys, on_seed, paper
from ..errors import CaseError

#: The ``[network]`` keys that choose the pack (the rest of a row's case is the row's).
PACK_FIELDS = ("pack", "radius_min_fraction", "radius_max_fraction", "pack_seed")


@dataclass(frozen=True)
class OnPack:
    """The pack keys ("network.pack", …) and values; none: the square lattice."""

    changes: tuple[tuple[str, Any], ...] = ()

    @classmethod
    def from_sets(cls, sets: Mapping[str, Any], where: str = "--set") -> OnPack:
        """From ``--set`` pairs; a key other than the pack's, or a value out of its
        range, is a :class:`~hmpnm.errors.CaseError` naming it."""
        allowed = ", ".join(f"network.{f}" for f in PACK_FIELDS)
        for key in sets:
            section, _, name = key.partition(".")
            if section != "network" or name not in PACK_FIELDS:
                raise CaseError(f"{where}: {key!r} cannot be changed here; allowed: {allowed}")
        on = cls(tuple(sorted(sets.items())))
        unread = [k for k in sets if k != "network.pack" and on.kind != "random"]
        if unread:
            raise CaseError(f"{where}: {unread[0]} is read only on a random pack (network.pack)")
        on.case(paper("S17"))  # the values' types and ranges, checked before any work
        return on

    @property
    def kind(self) -> str:
        """The pack generator: "square", "hexagonal" or "random"."""
        return str(dict(self.changes).get("network.pack", "square"))

    @property
    def is_square(self) -> bool:
        return self.kind == "square"

    @property
    def label(self) -> str:
        """Appended to a row's name off the square lattice ("" on it)."""
        return "" if self.is_square else f" on {self.kind} packs"

    def case(self, case: Case, seed: int | None = None) -> Case:
        """``case`` on this pack; with ``seed``, on network seed ``seed`` (and on a
        random pack the pack's seed too, :func:`~hmpnm.case.on_seed`: the given
        ``network.pack_seed`` plus ``seed``)."""
        if self.changes:
            case = apply_keys(case, dict(self.changes), "--set")
        if seed is None:
            return case
        first = int(dict(self.changes).get("network.pack_seed", 0))
        out = on_seed(case, seed)
        return out.replace(**{"network.pack_seed": first + seed}) if first else out

    def ip_network(self, n: int, seed: int, domain: str = "quarter") -> nw.Network:
        """The network of a flow-only row: the lattice of grain radius 1 mm and spacing
        2a, or S17's pack (its grains, E* and σ') off the lattice, on ``seed``."""
        if self.is_square:
            return nw.lattice(n=n, domain=domain, seed=seed)
        case = paper("S17").replace(**{"network.n": n, "network.domain": domain})
        return nw.from_case(self.case(case, seed=seed))

    def describe(self) -> str:
        """One line for a report: the pack and its keys."""
        if not self.changes:
            return "the square lattice"
        return ", ".join(f"{k} = {v!r}" for k, v in self.changes)


#: The square lattice, every study's default pack.
SQUARE = OnPack()
