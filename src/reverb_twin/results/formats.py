"""The manifests of the three commands that write a results folder, as the one reader
(:mod:`reverb_twin.results.manifest`) reads them and the folder base
(:mod:`reverb_twin.results.lifecycle`) recognises them:

- ``reproduce``: ``manifest.json`` (content: :func:`reverb_twin.results.storage.make_manifest`);
  the same experiment is the same config (fingerprint), runs, seed and controller;
- ``sweep``: ``sweep.json`` (:mod:`reverb_twin.studies.sweep.manifest`); the same spec
  entries (schemes, seeds, runs, eval_seed, controller), swept fields and point configs;
- ``calibrate``: ``calibration-manifest.json`` (:mod:`reverb_twin.studies.calibration.outputs`);
  the same spec identity (its files, parameters, targets, controller and policy sha256, runs
  and seeds).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from reverb_twin.results.manifest import ManifestFormat
from reverb_twin.results.records import SchemeRecord

OLD_REPRODUCE_FORMATS: dict[Any, str] = {
    1: "it was written without checksums (reverb-twin 0.1.0), so its completeness cannot be "
    "verified",
    2: "its episode tables are CSV files, which this version no longer reads (they are Parquet "
    "now)",
    3: "it does not record which training seed's policy drove which runs, so its figures across "
    "seeds cannot be made (its summary.json and figures stay readable)",
}
"""Why a reproduce manifest of an older format is refused."""


def _check_records(path: Path, manifest: dict[str, Any]) -> None:
    for scheme, record in manifest["completed"].items():
        SchemeRecord.from_json(f"{path}: completed.{scheme}", record)


REPRODUCE = ManifestFormat(
    kind="reproduce",
    file="manifest.json",
    version_key="format_version",
    version=4,  # 4: runs split by training seed (records' parts); 3: Parquet; 2: CSV; 1: no sums
    fields={
        "config": dict,
        "config_fingerprint": str,
        "runs": int,
        "seed": int,
        "schemes": list,
        "controller": str,
        "completed": dict,
    },
    identity=lambda m: {n: m.get(n) for n in ("config_fingerprint", "runs", "seed", "controller")},
    folder_noun="results",
    this="this run",
    other="a different experiment",
    kind_required=False,  # format 3 had no kind field before reverb-twin 0.3
    old_versions=OLD_REPRODUCE_FORMATS,
    check=_check_records,
    marks=("episodes", "summary.json", "summary.csv"),
)

SWEEP_IDENTITY = ("schemes", "seeds", "runs", "eval_seed", "controller")
"""The spec entries that make two sweeps the same experiment, with their fields and each
point's config (by fingerprint)."""


def _sweep_identity(manifest: Mapping[str, Any]) -> dict[str, Any]:
    points = manifest["points"]
    return {
        **{name: manifest["spec"].get(name) for name in SWEEP_IDENTITY},
        "fields": manifest["fields"],
        "points": [p.get("config_fingerprint") if isinstance(p, dict) else None for p in points],
    }


def _sweep_points_difference(name: str, old: Any, new: Any) -> str | None:
    if name != "points":
        return None  # said with both values
    if len(old) != len(new):
        return f"points: folder has {len(old)}, this spec has {len(new)}"
    changed = [i for i, (a, b) in enumerate(zip(old, new, strict=True)) if a != b]
    return f"points {changed[:5]}: their configs differ (config fingerprint)"


SWEEP = ManifestFormat(
    kind="sweep",
    file="sweep.json",
    version_key="format",
    version=1,
    fields={"spec": dict, "fields": list, "points": list, "completed": dict, "policies": dict},
    identity=_sweep_identity,
    folder_noun="sweep",
    this="this spec",
    other="another spec",
    describe=_sweep_points_difference,
    marks=("points", "episodes.parquet", "summary.parquet"),
)

CALIBRATE = ManifestFormat(
    kind="calibrate",
    file="calibration-manifest.json",
    version_key="format",
    version=1,
    fields={"spec": dict},
    identity=lambda m: dict(m["spec"]),
    folder_noun="calibration",
    this="this spec",
    other="another spec",
    marks=("study.journal", "calibration.json", "trials.parquet"),
)

FORMATS = (REPRODUCE, SWEEP, CALIBRATE)
"""Every command's manifest: a folder holding one is that command's."""
