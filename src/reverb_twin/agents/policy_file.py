"""Policy files: a trained PPO actor-critic with its normalization statistics and its config.

A policy file is a zip of exactly three members, none of which can hold code:

- ``meta.json``: scheme, format version, the config it was trained with, the architecture of
  the network (``net_arch``, ``use_sde``, ``log_std_init``), VecNormalize's ``clip_obs`` and
  ``epsilon``, and training facts (seed, timesteps, seconds);
- ``weights.npz``: the actor-critic's state dict, one plain float array per key;
- ``normalization.npz``: the observation running ``mean`` and ``var`` of VecNormalize.

Loading never unpickles. It reads each member with a bounded size, parses JSON, checks each
``.npy`` header (a float dtype, a data size that matches its shape) before
``np.load(allow_pickle=False)``, and keeps the weights only if every key, shape and dtype is
that of the state dict Stable-Baselines3's ``ActorCriticPolicy`` has under the config and
architecture (:func:`~reverb_twin.agents.numpy_actor.state_dict_shapes`) and every value is
finite. Anything else is a :class:`PolicyError` naming the file. A loaded policy acts in numpy
(:class:`~reverb_twin.agents.numpy_actor.NumpyActor`): neither torch nor SB3 is imported here.
"""

from __future__ import annotations

import io
import itertools
import json
import math
import re
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from reverb_twin.agents.numpy_actor import NumpyActor, hidden_widths, state_dict_shapes
from reverb_twin.core.config.checks import ConfigError
from reverb_twin.core.config.schema import LOG_STD_INIT, Config, config_from_dict
from reverb_twin.core.engine import TwinEngine
from reverb_twin.core.schemes import is_scheme, scheme_names
from reverb_twin.core.validation import validate
from reverb_twin.results.atomic import atomic_write_bytes

COMPATIBLE_SECTIONS = ("plant", "network", "twin", "agent")
"""Config sections a policy depends on: the dynamics, what it observes, its action and reward.
The channel (watts only, which the agent never sees) and PPO's own settings may differ."""

FORMAT_VERSION = 2
MEMBERS = ("meta.json", "weights.npz", "normalization.npz")
MAX_FILE_BYTES = 64 << 20
"""The largest policy file read at all; a (2048, 2048) network takes about 35 MB."""
MAX_MEMBER_BYTES = 64 << 20
"""The largest uncompressed member, declared or actually read."""
MAX_COMPRESSION_RATIO = 100
"""Float weights deflate about 1.1x and JSON about 3x; a zip bomb reaches 1000x."""
MAX_MEMBERS = 64
"""Far more than an MlpPolicy state dict holds (13 arrays with two hidden layers)."""


class PolicyError(ValueError):
    """A policy file is missing, corrupted, or was trained under an incompatible config."""


@dataclass
class TrainedPolicy:
    """A PPO policy ready to act on raw env observations (it normalizes them itself): the
    weights of SB3's ``ActorCriticPolicy`` (its state dict, one float32 array per key), the
    ``architecture`` they were built with (net_arch, use_sde, log_std_init) and VecNormalize's
    frozen statistics. It acts in numpy (:attr:`actor`); training builds one from its live
    network (:func:`reverb_twin.agents.ppo.policy_from_model`)."""

    scheme: str
    weights: dict[str, np.ndarray]
    architecture: dict[str, Any]
    obs_mean: np.ndarray
    obs_var: np.ndarray
    config: Config
    meta: dict[str, Any] = field(default_factory=dict)
    clip_obs: float = 10.0
    epsilon: float = 1e-8
    actor: NumpyActor = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        self.actor = NumpyActor.from_weights(
            self.weights, self.obs_mean, self.obs_var, self.clip_obs, self.epsilon
        )

    def normalize(self, observation: np.ndarray) -> np.ndarray:
        """VecNormalize's observation transform with the frozen training statistics."""
        return self.actor.normalize(observation)

    def act(self, observation: np.ndarray) -> np.ndarray:
        """Deterministic actions (N, action_dim) for a batch of observations (N, obs_dim), as
        SB3's ``predict(deterministic=True)`` gives them (:mod:`.numpy_actor`)."""
        return self.actor.act(observation)

    def describe(self) -> str:
        """A one-line description: PPO, its timesteps and training seed."""
        steps = self.meta.get("total_timesteps", "?")
        return f"PPO, {steps} timesteps, seed {self.meta.get('seed', '?')}"

    def save(self, path: str | Path) -> Path:
        """Write the policy file atomically (a temp file in the same folder, then rename).

        Refuses weights that :func:`load_policy` would not take back: other keys, shapes or
        dtypes than the network for this scheme, config and architecture has, or not finite.
        """
        path = Path(path)
        atomic_write_bytes(path, self.to_bytes())
        return path

    def to_bytes(self) -> bytes:
        """The bytes of the policy file :meth:`save` writes, to move a policy between processes
        in its safe format (:func:`policy_from_bytes` reads them back)."""
        architecture = _architecture({"policy": self.architecture})
        check_weights(
            f"the {self.scheme} policy",
            self.weights,
            state_dict_shapes(*env_sizes(self.scheme, self.config), architecture),
        )
        meta = dict(
            self.meta,
            scheme=self.scheme,
            format_version=FORMAT_VERSION,
            config=self.config.to_dict(),
            policy=architecture,
            clip_obs=float(self.clip_obs),
            epsilon=float(self.epsilon),
        )
        archive_bytes = io.BytesIO()
        with zipfile.ZipFile(archive_bytes, "w", compression=zipfile.ZIP_DEFLATED) as archive:
            archive.writestr("meta.json", json.dumps(meta, indent=2))
            archive.writestr("weights.npz", _npz_bytes(self.weights))
            archive.writestr(
                "normalization.npz", _npz_bytes({"mean": self.obs_mean, "var": self.obs_var})
            )
        return archive_bytes.getvalue()


def _npz_bytes(arrays: dict[str, np.ndarray]) -> bytes:
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    return buffer.getvalue()


WEIGHT_DTYPE = np.dtype(np.float32)
"""The dtype of every weight: torch's default, in which SB3 trains."""


def env_sizes(scheme: str, config: Config) -> tuple[int, int]:
    """The observation and action sizes of ``scheme``'s env under ``config`` (from its engine)."""
    engine = TwinEngine(config, scheme, 1)
    return engine.observation_dim, engine.action_dim


def check_weights(
    name: str,
    weights: dict[str, np.ndarray],
    expected: dict[str, tuple[int, ...]],
    error: type[ValueError] = ValueError,
) -> None:
    """Refuse (an ``error`` naming ``name``) weights whose keys, shapes or dtypes are not
    ``expected``'s (float32 each), or one not finite."""
    if set(weights) != set(expected):
        odd = sorted(set(weights) ^ set(expected))[0]
        what = "lacks" if odd in expected else "holds an unexpected"
        raise error(f"{name}: its weights {what} array {odd!r}")
    for key, shape in expected.items():
        array = weights[key]
        if (array.shape, array.dtype) != (shape, WEIGHT_DTYPE):
            raise error(
                f"{name}: weight {key!r} is {array.dtype} {array.shape}, the "
                f"network needs {WEIGHT_DTYPE} {shape}"
            )
        if not np.all(np.isfinite(array)):
            raise error(f"{name}: weight {key!r} is not finite")


def config_differences(
    trained: Config, current: Config, sections: tuple[str, ...] = COMPATIBLE_SECTIONS
) -> list[str]:
    """The dotted fields of ``sections`` whose values differ, as 'field: trained -> current'."""
    a, b = trained.to_dict(), current.to_dict()
    return [
        f"{s}.{k}: {a[s][k]!r} -> {b[s][k]!r}" for s in sections for k in a[s] if a[s][k] != b[s][k]
    ]


# --- reading, bounded and without pickle --------------------------------------------------------
def _members(archive: zipfile.ZipFile, what: str) -> dict[str, zipfile.ZipInfo]:
    """The archive's members by name, refusing duplicates, paths, odd compression and bombs."""
    infos = archive.infolist()
    if len(infos) > MAX_MEMBERS:
        raise ValueError(f"{what} has {len(infos)} members, more than {MAX_MEMBERS}")
    members: dict[str, zipfile.ZipInfo] = {}
    for info in infos:
        name = info.filename
        if name in members:
            raise ValueError(f"{what} holds {name!r} twice")
        if not name or "/" in name or "\\" in name or name.startswith("."):
            raise ValueError(f"{what} holds {name!r}, a path rather than a plain member name")
        if info.compress_type not in (zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED):
            raise ValueError(f"{what}: {name!r} uses compression method {info.compress_type}")
        if info.file_size > MAX_MEMBER_BYTES:
            raise ValueError(
                f"{what}: {name!r} unpacks to {info.file_size} bytes, over {MAX_MEMBER_BYTES}"
            )
        if info.file_size > MAX_COMPRESSION_RATIO * max(info.compress_size, 1):
            raise ValueError(
                f"{what}: {name!r} is compressed {info.file_size / max(info.compress_size, 1):.0f}"
                f"x, over {MAX_COMPRESSION_RATIO}x (a zip bomb?)"
            )
        members[name] = info
    return members


def _read(archive: zipfile.ZipFile, info: zipfile.ZipInfo, what: str) -> bytes:
    """A member's bytes, inflating at most one byte past its declared size (at most the cap):
    a header that lies about the size can neither make the reader inflate more nor pass."""
    with archive.open(info) as handle:
        data = handle.read(info.file_size + 1)
    if len(data) != info.file_size:
        raise ValueError(
            f"{what}: {info.filename!r} unpacks to other than the {info.file_size} bytes its "
            "header says"
        )
    return data


_NPY_HEADERS = {
    (1, 0): np.lib.format.read_array_header_1_0,
    (2, 0): np.lib.format.read_array_header_2_0,
}


def _read_npy(data: bytes, what: str) -> np.ndarray:
    """One ``.npy``: its header must give a float dtype and the size of the data that follows."""
    stream = io.BytesIO(data)
    read_header = _NPY_HEADERS.get(np.lib.format.read_magic(stream))
    if read_header is None:
        raise ValueError(f"{what} is not a .npy array of format 1.0 or 2.0")
    shape, _, dtype = read_header(stream)
    if dtype.hasobject or dtype.kind != "f":
        raise ValueError(f"{what} holds an array of {dtype}, not of floats")
    if len(data) - stream.tell() != math.prod(shape) * dtype.itemsize:
        raise ValueError(f"{what}: its data does not match its shape {shape}")
    stream.seek(0)
    return np.load(stream, allow_pickle=False)


def _read_npz(data: bytes, names: set[str], what: str) -> dict[str, np.ndarray]:
    """The arrays ``names`` of an ``.npz``, refusing any missing or extra array."""
    with zipfile.ZipFile(io.BytesIO(data)) as archive:
        members = _members(archive, what)
        found = {name.removesuffix(".npy") for name in members}
        extra = sorted(found - names) or sorted(n for n in members if not n.endswith(".npy"))
        if extra:
            raise ValueError(f"{what} holds an unexpected array {extra[0]!r}")
        missing = sorted(names - found)
        if missing:
            raise ValueError(f"{what} has no array {missing[0]!r}")
        return {
            name: _read_npy(_read(archive, members[f"{name}.npy"], what), f"{what}[{name!r}]")
            for name in sorted(names)
        }


def _architecture(meta: dict[str, Any]) -> dict[str, Any]:
    """meta.json's network architecture, checked: ``net_arch`` a list of widths or a dict of
    ``pi`` and ``vf`` lists, ``use_sde`` a bool, ``log_std_init`` a finite number."""
    arch = meta.get("policy")
    if not isinstance(arch, dict) or set(arch) != {"net_arch", "use_sde", "log_std_init"}:
        raise ValueError("meta.json's 'policy' must hold net_arch, use_sde and log_std_init")
    net_arch = arch["net_arch"]
    nets = hidden_widths(net_arch) if isinstance(net_arch, dict | list) else {}
    if set(nets) != {"pi", "vf"} or not all(
        isinstance(widths, list)
        and all(isinstance(w, int) and not isinstance(w, bool) and w > 0 for w in widths)
        for widths in nets.values()
    ):
        raise ValueError(f"meta.json's net_arch {net_arch!r} is not a list of positive widths")
    # The hidden layers alone must fit the weights member (4 bytes per float32 weight).
    weights = sum(
        (a + 1) * b for widths in nets.values() for a, b in itertools.pairwise([1, *widths])
    )
    if 4 * weights > MAX_MEMBER_BYTES:
        raise ValueError(f"meta.json's net_arch {net_arch!r} is too large")
    if not isinstance(arch["use_sde"], bool):
        raise ValueError(f"meta.json's use_sde {arch['use_sde']!r} is not a boolean")
    log_std = arch["log_std_init"]
    if not _finite_number(log_std):
        raise ValueError(f"meta.json's log_std_init {log_std!r} is not a number")
    if log_std not in LOG_STD_INIT:
        raise ValueError(f"meta.json's log_std_init {log_std!r} is outside {LOG_STD_INIT}")
    return arch


def _finite_number(value: Any) -> bool:
    """Whether ``value`` is an int or float (not a bool) of finite float value: JSON's ints are
    unbounded, and one past float's range is no finite number (nor an OverflowError)."""
    if not isinstance(value, int | float) or isinstance(value, bool):
        return False
    try:
        return math.isfinite(value)
    except OverflowError:
        return False


def _corrupted(name: str, err: Exception) -> PolicyError:
    """A one-line error for a damaged file, whatever the reader's message looked like."""
    return PolicyError(f"{name} is corrupted ({type(err).__name__}: {' '.join(str(err).split())})")


def _read_archive(data: bytes) -> tuple[set[str], dict[str, bytes]]:
    """A policy zip's member names, and the bytes of those of :data:`MEMBERS` it holds."""
    with zipfile.ZipFile(io.BytesIO(data)) as archive:
        members = _members(archive, "the policy zip")
        found = {n: _read(archive, members[n], "the policy zip") for n in MEMBERS if n in members}
    return set(members), found


_ERRORS = (
    zipfile.BadZipFile,
    zlib.error,
    EOFError,
    ValueError,
    OSError,
    RuntimeError,
    ArithmeticError,
)
"""What reading a damaged file raises: zipfile, zlib, numpy's header parser, json (a
RecursionError, too deeply nested, is a RuntimeError), an encrypted member, a number out of
range in the network's construction (an OverflowError)."""


def file_name(path: str | Path) -> str:
    """How errors name the policy file at ``path``."""
    return f"policy file {str(path)!r}"


def read_policy_file(path: str | Path) -> bytes:
    """The bytes of the policy file at ``path``, read up to :data:`MAX_FILE_BYTES`; a
    :class:`PolicyError` naming it when it is missing, too large or cannot be read."""
    path = Path(path)
    name = file_name(path)
    if path.is_dir():
        raise PolicyError(f"{name} is a folder, not a policy file (a .zip that train saved)")
    if not path.is_file():
        raise PolicyError(f"{name} does not exist")
    try:
        if path.stat().st_size > MAX_FILE_BYTES:
            raise ValueError(f"it is larger than {MAX_FILE_BYTES} bytes")
        return path.read_bytes()
    except _ERRORS as err:
        raise _corrupted(name, err) from None


def load_policy(
    path: str | Path, config: Config | None = None, scheme: str | None = None
) -> TrainedPolicy:
    """Load a policy file; refuse it if its scheme or config does not match the ones given."""
    return policy_from_bytes(read_policy_file(path), config, scheme, file_name(path))


def check_fit(
    name: str,
    trained_scheme: str,
    trained_config: Config,
    scheme: str | None = None,
    config: Config | None = None,
) -> None:
    """Refuse a policy (called ``name``) trained for another scheme than ``scheme``, or under a
    config whose :data:`COMPATIBLE_SECTIONS` differ from ``config``'s (None: not checked)."""
    if scheme is not None and trained_scheme != scheme:
        raise PolicyError(f"{name} was trained for scheme {trained_scheme!r}, not {scheme!r}")
    if config is not None:
        diffs = config_differences(trained_config, config)
        if diffs:
            raise PolicyError(
                f"{name} was trained under another config; these fields "
                f"differ (trained -> current): {'; '.join(diffs)}. Retrain with "
                f"`reverb-twin train --scheme {trained_scheme}` under this config."
            )


def policy_from_bytes(
    data: bytes,
    config: Config | None = None,
    scheme: str | None = None,
    name: str = "the policy bytes",
) -> TrainedPolicy:
    """:func:`load_policy` on the bytes of a policy file (:meth:`TrainedPolicy.to_bytes`), with
    the same checks; ``name`` says in errors where the bytes came from."""
    try:
        if len(data) > MAX_FILE_BYTES:
            raise ValueError(f"it is larger than {MAX_FILE_BYTES} bytes")
        names, members = _read_archive(data)
        meta = json.loads(members["meta.json"]) if "meta.json" in members else None
    except _ERRORS as err:
        raise _corrupted(name, err) from None
    if not isinstance(meta, dict):
        raise PolicyError(f"{name} is corrupted: it has no meta.json object")
    version = meta.get("format_version")
    if not isinstance(version, int) or isinstance(version, bool):
        raise PolicyError(f"{name} is corrupted: its meta.json has no format_version")
    if version != FORMAT_VERSION:
        scheme_hint = meta.get("scheme") if is_scheme(meta.get("scheme")) else "SCHEME"
        raise PolicyError(
            f"{name} has format version {version}; this reverb-twin reads only version "
            f"{FORMAT_VERSION} (plain arrays, no pickled objects). Retrain it with "
            f"`reverb-twin train --scheme {scheme_hint}`."
        )
    if names != set(MEMBERS):
        odd = sorted(names ^ set(MEMBERS))[0]
        raise PolicyError(
            f"{name} is corrupted: it {'lacks' if odd in MEMBERS else 'holds an unexpected'} "
            f"member {odd!r} (a policy file holds exactly {', '.join(MEMBERS)})"
        )
    if not is_scheme(meta.get("scheme")):
        raise PolicyError(
            f"{name} is for scheme {meta.get('scheme')!r}, which is not registered (registered: "
            f"{', '.join(scheme_names())}); register a scheme of your own first, e.g. with "
            "`reverb-twin --import MODULE`"
        )
    try:
        trained_config = validate(config_from_dict(meta["config"]))
    except (ConfigError, KeyError, TypeError, ValueError, AttributeError) as err:
        raise PolicyError(f"{name} holds an invalid config ({type(err).__name__}: {err})") from None
    check_fit(name, meta["scheme"], trained_config, scheme, config)
    try:
        architecture = _architecture(meta)
        for key in ("clip_obs", "epsilon"):
            if not (_finite_number(meta.get(key)) and meta[key] > 0):
                raise ValueError(f"meta.json's {key} {meta.get(key)!r} is not a positive number")
        norm = _read_npz(members["normalization.npz"], {"mean", "var"}, "normalization.npz")
        obs_dim, action_dim = env_sizes(meta["scheme"], trained_config)
        expected = state_dict_shapes(obs_dim, action_dim, architecture)
        weights = _read_npz(members["weights.npz"], set(expected), "weights.npz")
    except _ERRORS as err:
        raise _corrupted(name, err) from None
    shape = (obs_dim,)
    obs_mean, obs_var = norm["mean"], norm["var"]
    if obs_mean.shape != shape or obs_var.shape != shape:
        raise PolicyError(
            f"{name} is corrupted: its normalization statistics (mean "
            f"{obs_mean.shape}, var {obs_var.shape}) do not fit the model's observations {shape}"
        )
    if not (np.all(np.isfinite(obs_mean)) and np.all(np.isfinite(obs_var) & (obs_var >= 0))):
        raise PolicyError(
            f"{name} is corrupted: its normalization statistics are not "
            "finite, or a variance is negative"
        )
    check_weights(f"{name} is corrupted", weights, expected, PolicyError)
    return TrainedPolicy(
        scheme=meta["scheme"],
        weights=weights,
        architecture=architecture,
        obs_mean=obs_mean,
        obs_var=obs_var,
        config=trained_config,
        meta=meta,
        clip_obs=float(meta["clip_obs"]),
        epsilon=float(meta["epsilon"]),
    )


SHIPPED_POLICIES = Path(__file__).parent / "policies"
"""The package's trained policies: ``<scheme>/seed<k>.zip`` for the paper's Mountain Car,
``<plant>/<scheme>/seed<k>.zip`` for another plant. The file name is the training seed (a
meta.json's ``seed`` is that of the attempt kept, which differs after a restart)."""
_SEED_FILE = re.compile(r"seed(0|[1-9][0-9]*)\.zip")


def shipped_policy_folder(scheme: str, plant: str = "mountain_car") -> Path:
    """The folder of ``scheme``'s shipped policies for ``plant``, one file per training seed."""
    folder = SHIPPED_POLICIES if plant == "mountain_car" else SHIPPED_POLICIES / plant
    return folder / scheme


def shipped_seed_path(scheme: str, seed: int, plant: str = "mountain_car") -> Path:
    """The shipped policy file of ``scheme`` on ``plant`` trained with ``seed``."""
    return shipped_policy_folder(scheme, plant) / f"seed{seed}.zip"


def shipped_seeds(scheme: str, plant: str = "mountain_car") -> list[int]:
    """The training seeds of ``scheme``'s shipped policies for ``plant``, sorted ([] if none)."""
    folder = shipped_policy_folder(scheme, plant)
    if not folder.is_dir():
        return []
    found = (_SEED_FILE.fullmatch(p.name) for p in folder.iterdir() if p.is_file())
    return sorted(int(m.group(1)) for m in found if m)


def shipped_policy_path(scheme: str, plant: str = "mountain_car") -> Path:
    """The shipped policy of ``scheme`` for ``plant`` with the lowest training seed
    (:func:`shipped_seeds`; seed 0 where none is shipped, a path that does not exist)."""
    seeds = shipped_seeds(scheme, plant)
    return shipped_seed_path(scheme, seeds[0] if seeds else 0, plant)
