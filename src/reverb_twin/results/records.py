"""What a finished scheme of ``reproduce`` wrote: the record its manifest keeps as proof that the
scheme's results are complete (row count, run indices, the sha256 of every file), and which
training seed's policy drove which of its runs (:class:`SeedPart`)."""

from __future__ import annotations

import itertools
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from reverb_twin.results.errors import ResultsDamagedError


@dataclass(frozen=True)
class SeedPart:
    """The runs ``run_range`` (first, stop) of a scheme that one policy drove: the policy of
    training seed ``seed`` (None: a controller without one, the heuristic or a given policy
    file), described by ``controller``, whose file's sha256 is ``policy_sha256`` (None: no
    file)."""

    seed: int | None
    run_range: tuple[int, int]
    controller: str
    policy_sha256: str | None = None

    def to_json(self) -> dict[str, Any]:
        """The part as JSON-ready data for the manifest."""
        return {
            "seed": self.seed,
            "run_range": list(self.run_range),
            "controller": self.controller,
            "policy_sha256": self.policy_sha256,
        }

    @classmethod
    def from_json(cls, where: str, data: Any) -> SeedPart:
        """A part read back from the manifest's ``data``; a ResultsDamagedError names ``where``
        if it is malformed.
        """
        if not isinstance(data, Mapping):
            raise ResultsDamagedError(f"{where} is not an object")
        try:
            seed, (first, stop) = data["seed"], data["run_range"]
            controller, digest = data["controller"], data["policy_sha256"]
        except (KeyError, TypeError, ValueError) as err:
            raise ResultsDamagedError(f"{where} lacks or garbles {err}") from None
        if not (seed is None or _is_int(seed)) or not (_is_int(first) and _is_int(stop)):
            raise ResultsDamagedError(f"{where}: seed and run_range must be integers")
        if not isinstance(controller, str) or not isinstance(digest, str | None):
            raise ResultsDamagedError(f"{where}: controller and policy_sha256 must be strings")
        return cls(seed, (first, stop), controller, digest)


@dataclass(frozen=True)
class SchemeRecord:
    """What a finished scheme wrote: the proof that its results are complete.

    ``files`` maps each data file (relative to the folder) to its sha256; ``rows`` and
    ``run_range`` (first, stop) say which episode rows ``episodes/<scheme>.parquet`` must hold;
    ``parts`` split that range, in run order and without a gap, by the policy that drove it (one
    part per training seed).
    """

    rows: int
    run_range: tuple[int, int]
    files: dict[str, str]
    controller: str
    command: str | None = None
    parts: tuple[SeedPart, ...] = ()

    def seeds(self) -> list[int]:
        """The training seeds of the policies that drove the runs (none for the heuristic)."""
        return [p.seed for p in self.parts if p.seed is not None]

    def to_json(self) -> dict[str, Any]:
        """The record as JSON-ready data for the manifest."""
        return {
            "rows": self.rows,
            "run_range": list(self.run_range),
            "files": dict(self.files),
            "controller": self.controller,
            "command": self.command,
            "parts": [p.to_json() for p in self.parts],
        }

    @classmethod
    def from_json(cls, where: str, data: Any) -> SchemeRecord:
        """Parse a record; :class:`ResultsDamagedError` naming ``where`` and the field if bad."""
        if not isinstance(data, Mapping):
            raise ResultsDamagedError(f"{where} is not an object")
        try:
            rows, (first, stop) = data["rows"], data["run_range"]
            files, controller = data["files"], data["controller"]
            command, parts = data.get("command"), data.get("parts")
        except (KeyError, TypeError, ValueError) as err:
            raise ResultsDamagedError(f"{where} lacks or garbles {err}") from None
        if not all(_is_int(v) for v in (rows, first, stop)) or rows != stop - first:
            raise ResultsDamagedError(f"{where}: rows {rows!r} and run_range do not agree")
        if not isinstance(files, Mapping) or not all(
            isinstance(k, str) and isinstance(v, str) for k, v in files.items()
        ):
            raise ResultsDamagedError(f"{where}.files must map file names to sha256 digests")
        if not isinstance(controller, str) or not isinstance(command, str | None):
            raise ResultsDamagedError(f"{where}: controller and command must be strings")
        if not isinstance(parts, list) or not parts:
            raise ResultsDamagedError(f"{where}.parts must list the runs of each policy")
        seed_parts = tuple(
            SeedPart.from_json(f"{where}.parts[{i}]", p) for i, p in enumerate(parts)
        )
        edges = [first, *(p.run_range[1] for p in seed_parts)]
        starts = [p.run_range[0] for p in seed_parts]
        if (
            starts != edges[:-1]
            or edges[-1] != stop
            or any(a >= b for a, b in itertools.pairwise(edges))
        ):
            raise ResultsDamagedError(
                f"{where}.parts do not split run_range {first}..{stop - 1} in order"
            )
        return cls(rows, (first, stop), dict(files), controller, command, seed_parts)


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)
