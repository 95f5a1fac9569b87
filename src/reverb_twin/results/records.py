"""What a finished scheme of ``reproduce`` wrote: the record its manifest keeps as proof that the
scheme's results are complete (row count, run indices, the sha256 of every file)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from reverb_twin.results.errors import ResultsDamagedError


@dataclass(frozen=True)
class SchemeRecord:
    """What a finished scheme wrote: the proof that its results are complete.

    ``files`` maps each data file (relative to the folder) to its sha256; ``rows`` and
    ``run_range`` (first, stop) say which episode rows ``episodes/<scheme>.parquet`` must hold.
    """

    rows: int
    run_range: tuple[int, int]
    files: dict[str, str]
    controller: str
    command: str | None = None

    def to_json(self) -> dict[str, Any]:
        return {
            "rows": self.rows,
            "run_range": list(self.run_range),
            "files": dict(self.files),
            "controller": self.controller,
            "command": self.command,
        }

    @classmethod
    def from_json(cls, where: str, data: Any) -> SchemeRecord:
        """Parse a record; :class:`ResultsDamagedError` naming ``where`` and the field if bad."""
        if not isinstance(data, Mapping):
            raise ResultsDamagedError(f"{where} is not an object")
        try:
            rows, (first, stop) = data["rows"], data["run_range"]
            files, controller = data["files"], data["controller"]
            command = data.get("command")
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
        return cls(rows, (first, stop), dict(files), controller, command)


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)
