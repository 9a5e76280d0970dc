"""A Stable-Baselines3 model file (`model.save(...)`, a .zip) read as a teacher, without
unpickling anything.

Supported: DQN, QR-DQN (sb3-contrib), PPO and A2C with MlpPolicy, a Discrete action space
and a 1-D Box observation, written by SB3 1.x (2021) to 2.x. SB3's own loader unpickles the
cloudpickled fields of `data` (it would run any code a file carries); this reader never
does. What it reads, and how:

- the zip archive: bounded before anything is inflated (limits.MAX_SB3_*): the size of its
  central directory (from the end record, before zipfile lists it), the member count, each
  member's declared size, their total, the compression ratio; then only `data`,
  `policy.pth` and `_stable_baselines3_version` are read.
- `data`: plain JSON (json.loads). A field that is not plain JSON is stored by SB3 as
  {":type:", ":serialized:" (base64 cloudpickle), and its JSON-able attributes}: the spaces'
  shape, n, low and high come from those attributes; the policy class's name and the
  classes named in a pickled `policy_kwargs` (the activation) from an opcode scan of the
  pickle (pickletools.genops, which parses and never builds: `pickle_globals`).
- `policy.pth`: torch.load(weights_only=True) (tensors and plain data only); the forward
  pass is rebuilt from its keys (`q_net.q_net.*` DQN, `quantile_net.quantile_net.*`
  QR-DQN, `mlp_extractor.shared_net.*` (SB3 < 1.8) + `mlp_extractor.policy_net.*` +
  `action_net.*` PPO/A2C), checked to chain from the observation size to the actions and
  to agree with `net_arch`.

The teacher (`SB3Teacher`) computes what SB3's `model.predict(obs, deterministic=True)`
computes, with the same torch operations: argmax of the Q values (QR-DQN: the mean over
quantiles), or of the action probabilities (PPO, A2C).
"""

from __future__ import annotations

import base64
import binascii
import io
import json
import pickle
import re
import warnings
import zipfile
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from hypersnn_codegen.errors import HypersnnError
from hypersnn_codegen.limits import (MAX_CONTAINER_ITEMS, MAX_HIDDEN_LAYERS, MAX_SB3_DATA_BYTES,
                                     MAX_SB3_STATE_ELEMENTS, MAX_TENSOR_ELEMENTS, MAX_WIDTH, check_network)
from hypersnn_codegen.training.sb3_archive import archive_names, open_zip, pickle_globals, read_members, short

ALGORITHMS = ("DQN", "QR-DQN", "PPO", "A2C")
SUPPORTED = "DQN, QR-DQN, PPO or A2C with MlpPolicy, Discrete actions and a 1-D Box observation"

# The activations SB3's policies may be given (policy_kwargs activation_fn), by the name of
# their class in torch.nn.modules.activation; SB3 builds each with no arguments.
ACTIVATIONS = {"ReLU": nn.ReLU, "Tanh": nn.Tanh, "ELU": nn.ELU, "LeakyReLU": nn.LeakyReLU, "SiLU": nn.SiLU,
               "GELU": nn.GELU, "Sigmoid": nn.Sigmoid, "ReLU6": nn.ReLU6, "SELU": nn.SELU, "CELU": nn.CELU,
               "Softplus": nn.Softplus, "Mish": nn.Mish, "Hardswish": nn.Hardswish, "Hardtanh": nn.Hardtanh}
_ACTIVATION_MODULE = "torch.nn.modules.activation"
DEFAULT_ACTIVATION = {"DQN": "ReLU", "QR-DQN": "ReLU", "PPO": "Tanh", "A2C": "Tanh"}  # SB3's defaults
DEFAULT_NET_ARCH = [64, 64]  # SB3's for the MlpPolicy of all four (PPO/A2C: pi [64, 64])
DEFAULT_QUANTILES = 200  # sb3-contrib's QR-DQN n_quantiles

# The policy classes read, as the pickle of `policy_class` names them (MlpPolicy is an alias).
_POLICY_CLASSES = {("stable_baselines3.dqn.policies", "DQNPolicy"): "q",
                   ("sb3_contrib.qrdqn.policies", "QRDQNPolicy"): "quantile",
                   ("stable_baselines3.common.policies", "ActorCriticPolicy"): "actor-critic"}

# policy_kwargs keys that do not change the greedy action of a Discrete MlpPolicy
# (optimizer, initialisation, continuous-action and image options; the features extractor
# must be the plain flatten one, checked apart), and the ones read.
_KWARGS_WITHOUT_EFFECT = {"optimizer_class", "optimizer_kwargs", "ortho_init", "log_std_init", "normalize_images",
                          "share_features_extractor", "full_std", "use_expln", "squash_output", "use_sde",
                          "sde_net_arch", "features_extractor_kwargs", "features_extractor_class"}
_KWARGS_READ = {"net_arch", "activation_fn", "n_quantiles"}
_FLATTEN = ("stable_baselines3.common.torch_layers", "FlattenExtractor")
# modules of the optimizer classes a pickled policy_kwargs may refer to (A2C's zoo settings
# use SB3's TF-like RMSprop)
_OPTIMIZER_MODULES = ("torch.optim.", "stable_baselines3.common.sb2_compat.rmsprop_tf_like")

# The state-dict keys of each kind of policy besides its action path (never used to act).
_OTHER_KEYS = {"q": ("q_net_target.q_net.",), "quantile": ("quantile_net_target.quantile_net.",),
               "actor-critic": ("mlp_extractor.value_net.", "value_net.")}

_CLASS_TEXT = re.compile(r"<class '([A-Za-z_][\w.]*)\.([A-Za-z_]\w*)'>\Z")
_VERSION = re.compile(r"[0-9A-Za-z.+_-]{1,40}\Z")


def is_sb3_archive(raw: bytes, where: str) -> bool:
    """A Stable-Baselines3 save: a zip with a `data` or a `policy.pth` member (it needs both:
    read_model names the missing one). A torch.save file is a zip too, with its records under
    one folder: never these names."""
    return bool({"data", "policy.pth"} & archive_names(raw, where))


# --- the data JSON and the names in its pickles --------------------------------------------

def _blob_globals(entry: dict, field: str, where: str) -> list[tuple[str, str]]:
    text = entry.get(":serialized:")
    if not isinstance(text, str):
        raise HypersnnError(f"{where}: data field {field!r} has no readable ':serialized:' text")
    try:
        return pickle_globals(base64.b64decode(text, validate=True))
    except (binascii.Error, ValueError):
        raise HypersnnError(f"{where}: data field {field!r}: ':serialized:' is not base64 text") from None
    except Exception as e:  # noqa: BLE001 - genops on a damaged pickle fails in several ways
        raise HypersnnError(f"{where}: data field {field!r}: ':serialized:' is not a readable pickle "
                            f"({type(e).__name__})") from None


def _read_data(blob: bytes, where: str) -> dict:
    if len(blob) > MAX_SB3_DATA_BYTES:
        raise HypersnnError(f"{where}: refused: its data member is {len(blob)} bytes; at most {MAX_SB3_DATA_BYTES}")
    try:
        data = json.loads(blob.decode("utf-8"))
    except UnicodeDecodeError:
        raise HypersnnError(f"{where}: its data member is not UTF-8 text (SB3 writes JSON)") from None
    except json.JSONDecodeError as e:
        raise HypersnnError(f"{where}: its data member is not valid JSON ({e.msg} at line {e.lineno} "
                            f"column {e.colno})") from None
    except (RecursionError, ValueError) as e:  # nesting too deep; an integer of too many digits
        raise HypersnnError(f"{where}: its data member is not JSON this reader accepts "
                            f"({type(e).__name__})") from None
    if not isinstance(data, dict):
        raise HypersnnError(f"{where}: its data member is JSON but not an object (SB3 writes one)")
    return data


def _serialized(data: dict, field: str, where: str) -> dict:
    entry = data.get(field)
    if not isinstance(entry, dict) or ":serialized:" not in entry:
        raise HypersnnError(f"{where}: data has no field {field!r} as SB3 writes it "
                            "(a {':type:', ':serialized:', ...} entry)")
    return entry


def _whole(value, field: str, where: str, low: int, high: int) -> int:
    """An integer SB3 wrote as JSON or, for a numpy integer, as its str()."""
    if isinstance(value, str) and re.fullmatch(r"-?[0-9]{1,19}", value):
        value = int(value)
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise HypersnnError(f"{where}: data field {field} is {short(value)}, expected a whole number {low}..{high}")
    return value


def _bounds(text, n: int) -> np.ndarray | None:
    """A Box bound from its str() (numpy's print of the array, e.g. '[-4.8 -inf 0.41887903]'),
    or None where it cannot be read (numpy summarises long arrays with '...')."""
    if isinstance(text, (int, float)) and not isinstance(text, bool):
        return np.full(n, float(text))
    if not isinstance(text, str) or len(text) > 64 * (n + 1) or "..." in text:
        return None
    parts = text.replace("[", " ").replace("]", " ").replace(",", " ").split()
    try:
        values = np.array([float(p) for p in parts], dtype=np.float64)
    except ValueError:
        return None
    if len(values) == 1:
        return np.full(n, values[0])
    return values if len(values) == n else None


@dataclass(frozen=True)
class ObservationSpace:
    size: int
    dtype: str
    low: np.ndarray | None  # float64; None where the file's text cannot be read
    high: np.ndarray | None


def _observation_space(data: dict, where: str) -> ObservationSpace:
    entry = _serialized(data, "observation_space", where)
    kind = str(entry.get(":type:", "?"))
    if not kind.endswith(".spaces.box.Box'>"):
        more = " (a MultiInputPolicy model)" if "Dict" in kind else ""
        raise HypersnnError(f"{where}: its observation space is {short(kind)}{more}; supported: {SUPPORTED}")
    shape = entry.get("_shape", entry.get("shape"))  # gymnasium and gym >= 0.21: _shape; older gym: shape
    if not isinstance(shape, list) or len(shape) != 1:
        raise HypersnnError(f"{where}: its observation space has shape {short(shape)}; "
                            f"only a 1-D Box is supported (a CnnPolicy model has images)")
    size = _whole(shape[0], "observation_space shape", where, 1, MAX_WIDTH)
    dtype = str(entry.get("dtype", "?"))
    return ObservationSpace(size, dtype[:20], _bounds(entry.get("low"), size), _bounds(entry.get("high"), size))


def _action_count(data: dict, where: str) -> int:
    entry = _serialized(data, "action_space", where)
    kind = str(entry.get(":type:", "?"))
    if kind.endswith(".spaces.box.Box'>"):
        raise HypersnnError(f"{where}: a policy with continuous actions (a Box action space); "
                            f"supported: {SUPPORTED}")
    if not kind.endswith(".spaces.discrete.Discrete'>"):
        raise HypersnnError(f"{where}: its action space is {short(kind)}; supported: {SUPPORTED}")
    if _whole(entry.get("start", 0), "action_space start", where, -2**62, 2**62) != 0:
        raise HypersnnError(f"{where}: its Discrete action space starts at {entry.get('start')}; "
                            "only one starting at 0 is supported")
    return _whole(entry.get("n"), "action_space n", where, 2, MAX_WIDTH)


def _policy_kind(data: dict, where: str) -> str:
    entry = _serialized(data, "policy_class", where)
    names = _blob_globals(entry, "policy_class", where)
    if not names:
        raise HypersnnError(f"{where}: data field 'policy_class' names no class")
    module, name = names[0]
    kind = _POLICY_CLASSES.get((module, name))
    if kind is None:
        what = ("a CnnPolicy (image observations)" if "Cnn" in name else
                "a MultiInputPolicy (dict observations)" if "MultiInput" in name else
                f"policy class {short(module + '.' + name, 80)}")
        raise HypersnnError(f"{where}: {what}; supported: {SUPPORTED}")
    return kind


def _algorithm(kind: str, data: dict, where: str) -> str:
    if kind == "q":
        return "DQN"
    if kind == "quantile":
        return "QR-DQN"
    # PPO and A2C share ActorCriticPolicy; PPO's data has clip_range (and batch_size), A2C's
    # neither (TRPO, also an ActorCriticPolicy, has batch_size but no clip_range)
    if "clip_range" in data:
        return "PPO"
    if "n_steps" in data and "batch_size" not in data:
        return "A2C"
    raise HypersnnError(f"{where}: an actor-critic policy of an algorithm other than PPO or A2C "
                        f"(its data has neither's settings); supported: {SUPPORTED}")


def _class_name(value, field: str, where: str) -> tuple[str, str]:
    m = _CLASS_TEXT.match(value) if isinstance(value, str) else None
    if m is None:
        raise HypersnnError(f"{where}: policy_kwargs {field} is {short(value)}, not a class name")
    return m.group(1), m.group(2)


@dataclass(frozen=True)
class PolicyKwargs:
    net_arch: object  # the JSON value, or None (the default)
    activation: str | None  # a name of ACTIVATIONS, or None (the default)
    n_quantiles: int | None


def _policy_kwargs(data: dict, where: str) -> PolicyKwargs:
    """net_arch, the activation and n_quantiles from `policy_kwargs`: a plain JSON object, or
    (when it holds a class) a pickled dict whose items SB3 lists beside the blob (JSON
    values, or the str() of the others). The activation named there must be the one the
    pickle refers to; any other class it refers to must be an optimizer or the flatten
    extractor, and any other key one that leaves the greedy action alone."""
    entry = data.get("policy_kwargs", {})
    if entry is None:
        entry = {}
    if not isinstance(entry, dict):
        raise HypersnnError(f"{where}: data field policy_kwargs is {short(entry)}, expected an object")
    blob_names: list[tuple[str, str]] = []
    if ":serialized:" in entry:
        blob_names = _blob_globals(entry, "policy_kwargs", where)
        entry = {k: v for k, v in entry.items() if k not in (":type:", ":serialized:")}
    unknown = sorted(set(entry) - _KWARGS_READ - _KWARGS_WITHOUT_EFFECT)
    if unknown:
        raise HypersnnError(f"{where}: policy_kwargs {short(unknown[0])} is not an option this reader knows to "
                            f"leave the network unchanged; supported: {SUPPORTED}")
    if entry.get("features_extractor_class") not in (None, "<class 'stable_baselines3.common.torch_layers."
                                                           "FlattenExtractor'>"):
        raise HypersnnError(f"{where}: policy_kwargs features_extractor_class is "
                            f"{short(entry['features_extractor_class'], 100)}; only SB3's FlattenExtractor is read")
    if entry.get("features_extractor_kwargs") not in (None, {}):
        raise HypersnnError(f"{where}: policy_kwargs features_extractor_kwargs is set; only SB3's plain "
                            "FlattenExtractor is read")
    activation = None
    if "activation_fn" in entry:
        if not blob_names:
            raise HypersnnError(f"{where}: policy_kwargs activation_fn is plain JSON text, not a class as SB3 "
                                "writes it")
        module, name = _class_name(entry["activation_fn"], "activation_fn", where)
        if module != _ACTIVATION_MODULE or name not in ACTIVATIONS:
            raise HypersnnError(f"{where}: policy_kwargs activation_fn is {module}.{name}; known: "
                                f"{', '.join(ACTIVATIONS)} (torch.nn)")
        activation = name
    pickled = set()
    for module, name in blob_names:
        if module == _ACTIVATION_MODULE and name in ACTIVATIONS:
            pickled.add(name)
        elif not (module.startswith(_OPTIMIZER_MODULES) or (module, name) == _FLATTEN):
            raise HypersnnError(f"{where}: policy_kwargs refers to {short(module + '.' + name, 80)}, not an "
                                "activation, optimizer or SB3's FlattenExtractor")
    if pickled != ({activation} if activation else set()):
        # what SB3 would build is the pickle's class: the text beside it must say the same
        raise HypersnnError(f"{where}: policy_kwargs names activation {activation or 'none'} but its pickle "
                            f"refers to {', '.join(sorted(pickled)) or 'none'}")
    n_quantiles = None
    if "n_quantiles" in entry:
        n_quantiles = _whole(entry["n_quantiles"], "policy_kwargs n_quantiles", where, 1, MAX_WIDTH)
    return PolicyKwargs(entry.get("net_arch"), activation, n_quantiles)


def _widths(value, field: str, where: str) -> list[int]:
    if not isinstance(value, list) or len(value) > MAX_HIDDEN_LAYERS or not all(
            isinstance(w, int) and not isinstance(w, bool) and 1 <= w <= MAX_WIDTH for w in value):
        raise HypersnnError(f"{where}: policy_kwargs {field} is {short(value)}, expected a list of at most "
                            f"{MAX_HIDDEN_LAYERS} layer widths 1..{MAX_WIDTH}")
    return list(value)


def _action_path(net_arch, kind: str, where: str) -> list[int]:
    """The hidden widths between the observation and the action layer that `net_arch` asks
    for. Q networks: a list. Actor-critic: a dict (pi, vf) or a list; a list's leading
    integers are shared layers in SB3 < 1.8 and the policy's own in later versions (the
    same widths either way), and an SB3 1.x list may end with a dict (pi, vf)."""
    if net_arch is None:
        return list(DEFAULT_NET_ARCH)
    if kind != "actor-critic":
        return _widths(net_arch, "net_arch", where)
    if isinstance(net_arch, dict):
        return _widths(net_arch.get("pi", []), "net_arch pi", where)
    if not isinstance(net_arch, list):
        raise HypersnnError(f"{where}: policy_kwargs net_arch is {short(net_arch)}, expected a list or a dict")
    lead = [w for w in net_arch if not isinstance(w, dict)]
    tail = net_arch[len(lead):]
    if any(isinstance(w, dict) for w in net_arch[:len(lead)]) or len(tail) > 1 or (
            tail and net_arch[-1] is not tail[0]):
        raise HypersnnError(f"{where}: policy_kwargs net_arch is {short(net_arch)}: widths, then at most one "
                            "dict (pi, vf) at the end")
    widths = _widths(lead, "net_arch", where)
    if tail:
        widths += _widths(tail[0].get("pi", []), "net_arch pi", where)
    return widths


# --- policy.pth -----------------------------------------------------------------------------

def _check_torch_archive(blob: bytes, where: str) -> None:
    """policy.pth as torch.save writes it since torch 1.6: a zip of stored records (a
    compressed one could inflate far beyond the file inside torch's reader)."""
    if blob[:2] != b"PK":
        raise HypersnnError(f"{where}: policy.pth is not in torch's zip format (torch >= 1.6 writes it; "
                            "older torch's format is not read)")
    with open_zip(blob, f"{where}: policy.pth") as z:
        records = z.infolist()
    if len(records) > 4 * MAX_CONTAINER_ITEMS:
        raise HypersnnError(f"{where}: refused: policy.pth holds {len(records)} records; "
                            f"at most {4 * MAX_CONTAINER_ITEMS}")
    for r in records:
        if r.compress_type != zipfile.ZIP_STORED or r.file_size > len(blob):
            raise HypersnnError(f"{where}: refused: policy.pth record {short(r.filename)} is compressed or "
                                "larger than the file (torch.save stores records)")


def _state_dict(blob: bytes, where: str) -> dict[str, torch.Tensor]:
    _check_torch_archive(blob, where)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            sd = torch.load(io.BytesIO(blob), map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as e:
        text = str(e)
        if "global" in text.lower():
            found = re.search(r"GLOBAL ([\w.]+)", text)
            named = f" ({found.group(1)[:80]})" if found else ""
            raise HypersnnError(f"{where}: refused: policy.pth's pickle names a Python global{named}, which "
                                "torch.load(weights_only=True) does not build: loading it would run code") from None
        raise HypersnnError(f"{where}: policy.pth is not a readable torch file (malformed pickle)") from None
    except Exception as e:  # noqa: BLE001 - a damaged file makes torch's reader fail in any way
        first = str(e).strip().splitlines()[0][:100] if str(e).strip() else ""
        raise HypersnnError(f"{where}: policy.pth is not a readable torch file ({type(e).__name__}"
                            f"{': ' + first if first else ''})") from None
    if not isinstance(sd, dict) or len(sd) > MAX_CONTAINER_ITEMS:
        raise HypersnnError(f"{where}: policy.pth is not a state dict of at most {MAX_CONTAINER_ITEMS} tensors")
    total = 0
    for key, t in sd.items():
        if not isinstance(key, str) or len(key) > 200:
            raise HypersnnError(f"{where}: policy.pth has a key {short(key)}, not a parameter name")
        if not isinstance(t, torch.Tensor) or t.layout != torch.strided or not t.is_floating_point():
            raise HypersnnError(f"{where}: policy.pth {key} is not a dense float tensor")
        if t.numel() > MAX_TENSOR_ELEMENTS or not t.is_contiguous():
            raise HypersnnError(f"{where}: refused: policy.pth {key} has {t.numel()} elements"
                                f"{'' if t.is_contiguous() else ' in a strided view'}; at most "
                                f"{MAX_TENSOR_ELEMENTS} in a contiguous array")
        total += t.numel()
    if total > MAX_SB3_STATE_ELEMENTS:
        raise HypersnnError(f"{where}: refused: policy.pth has {total} elements in all; at most {MAX_SB3_STATE_ELEMENTS}")
    return sd


def _linears(sd: dict, prefix: str, where: str) -> list[tuple[str, torch.Tensor, torch.Tensor]]:
    """The nn.Linear layers of an SB3 nn.Sequential under `prefix`: (name, weight, bias) at
    the indices 0, 2, 4, ... (an activation, which has no parameters, follows each)."""
    found: dict[int, dict[str, torch.Tensor]] = {}
    for key, t in sd.items():
        if key.startswith(prefix):
            m = re.fullmatch(r"([0-9]{1,4})\.(weight|bias)", key[len(prefix):])
            if m is None:
                raise HypersnnError(f"{where}: policy.pth {short(key, 80)} is not a layer of an MlpPolicy")
            found.setdefault(int(m.group(1)), {})[m.group(2)] = t
    idx = sorted(found)
    if idx != list(range(0, 2 * len(idx), 2)):
        raise HypersnnError(f"{where}: policy.pth layers {prefix}{idx} are not the linear layers of an MlpPolicy "
                            "(indices 0, 2, 4, ...)")
    out = []
    for i in idx:
        if set(found[i]) != {"weight", "bias"}:
            raise HypersnnError(f"{where}: policy.pth {prefix}{i} has no "
                                f"{'bias' if 'weight' in found[i] else 'weight'}")
        out.append((f"{prefix}{i}", found[i]["weight"], found[i]["bias"]))
    return out


@dataclass(frozen=True)
class SB3Model:
    """What the file holds, as far as the teacher needs it."""

    algorithm: str  # ALGORITHMS
    version: str  # _stable_baselines3_version
    observation: ObservationSpace
    n_actions: int
    net_arch: list[int]  # hidden widths of the action path
    activation: str  # ACTIVATIONS
    n_quantiles: int | None  # QR-DQN
    layers: list[tuple[np.ndarray, np.ndarray]]  # (weight [out, in], bias) float32, in order
    env_steps: int  # num_timesteps in data (0 if absent)

    @property
    def description(self) -> str:
        return f"SB3 {self.algorithm} MlpPolicy {self.net_arch} {self.activation}"


def read_model(raw: bytes, where: str) -> SB3Model:
    """Read and check a Stable-Baselines3 .zip held in `raw`; every problem is one line."""
    members = read_members(raw, where, ("data", "policy.pth", "_stable_baselines3_version"), ("data", "policy.pth"))
    data = _read_data(members["data"], where)
    version = members.get("_stable_baselines3_version", b"unknown").decode("ascii", "replace").strip()
    if not _VERSION.match(version):
        raise HypersnnError(f"{where}: _stable_baselines3_version is {short(version)}, not a version")
    kind = _policy_kind(data, where)
    obs = _observation_space(data, where)
    n_actions = _action_count(data, where)
    algorithm = _algorithm(kind, data, where)
    kwargs = _policy_kwargs(data, where)
    widths = _action_path(kwargs.net_arch, kind, where)
    n_quantiles = (kwargs.n_quantiles or DEFAULT_QUANTILES) if kind == "quantile" else None
    sd = _state_dict(members["policy.pth"], where)

    if kind == "actor-critic":
        path = _linears(sd, "mlp_extractor.shared_net.", where) + _linears(sd, "mlp_extractor.policy_net.", where)
        if "action_net.weight" not in sd or "action_net.bias" not in sd:
            raise HypersnnError(f"{where}: policy.pth has no action_net.weight and action_net.bias "
                                f"(the {algorithm} action layer)")
        path.append(("action_net", sd["action_net.weight"], sd["action_net.bias"]))
        used = ("mlp_extractor.shared_net.", "mlp_extractor.policy_net.", "action_net.weight", "action_net.bias")
    else:
        prefix = "q_net.q_net." if kind == "q" else "quantile_net.quantile_net."
        path = _linears(sd, prefix, where)
        used = (prefix,)
        if not path:
            raise HypersnnError(f"{where}: policy.pth has no {prefix}* layers (the {algorithm} network)")
    stray = next((k for k in sd if not k.startswith(used + _OTHER_KEYS[kind])), None)
    if stray is not None:
        raise HypersnnError(f"{where}: policy.pth holds {short(stray, 80)}, which a {algorithm} MlpPolicy does not "
                            "have (a custom policy or features extractor is not read)")

    n_out = n_actions * (n_quantiles or 1)
    fan_in = obs.size
    layers = []
    for k, (name, w, b) in enumerate(path):
        last = k == len(path) - 1
        if w.dim() != 2 or b.shape != (w.shape[0],):
            raise HypersnnError(f"{where}: policy.pth {name} has weight {tuple(w.shape)} and bias {tuple(b.shape)}; "
                                "expected [out, in] and [out]")
        if w.shape[1] != fan_in:
            src = f"the observation's {fan_in} values" if k == 0 else f"the {fan_in} outputs of the layer before"
            raise HypersnnError(f"{where}: policy.pth {name}.weight takes {w.shape[1]} inputs, but it follows {src}")
        if last and w.shape[0] != n_out:
            want = (f"{n_actions} actions x {n_quantiles} quantiles" if n_quantiles else f"{n_actions} actions")
            raise HypersnnError(f"{where}: policy.pth {name} has {w.shape[0]} outputs; the action space needs {want}")
        fan_in = w.shape[0]
        w32, b32 = w.to(torch.float32).numpy().copy(), b.to(torch.float32).numpy().copy()
        if not (np.isfinite(w32).all() and np.isfinite(b32).all()):
            raise HypersnnError(f"{where}: policy.pth {name} holds NaN or infinite values")
        layers.append((w32, b32))
    hidden = [w.shape[0] for w, _ in layers[:-1]]
    if hidden != widths:
        raise HypersnnError(f"{where}: policy.pth's layers have hidden widths {hidden}, but net_arch in data asks "
                            f"for {widths}")
    check_network([obs.size, *hidden, n_out], f"{where}: its network")
    steps = data.get("num_timesteps", 0)
    steps = steps if isinstance(steps, int) and not isinstance(steps, bool) and 0 <= steps < 2**62 else 0
    return SB3Model(algorithm, version, obs, n_actions, hidden, kwargs.activation or DEFAULT_ACTIVATION[algorithm],
                    n_quantiles, layers, steps)


# --- the teacher ----------------------------------------------------------------------------

class SB3Teacher:
    """The greedy policy of an SB3 model, computed as SB3's predict(deterministic=True)
    computes it: the same nn.Linear and activation modules in the same order, then argmax
    of the Q values (QR-DQN: quantiles viewed [n, n_quantiles, n_actions], mean over the
    quantiles) or of the probabilities of torch's Categorical(logits=...) (PPO, A2C)."""

    def __init__(self, model: SB3Model):
        self.model = model
        mods: list[nn.Module] = []
        for k, (w, b) in enumerate(model.layers):
            lin = nn.Linear(w.shape[1], w.shape[0])
            with torch.no_grad():
                lin.weight.copy_(torch.from_numpy(w))
                lin.bias.copy_(torch.from_numpy(b))
            mods.append(lin)
            if k < len(model.layers) - 1:
                mods.append(ACTIVATIONS[model.activation]())
        self.net = nn.Sequential(*mods).eval()

    def scores(self, obs: np.ndarray) -> np.ndarray:
        """Per state and action: the Q value (DQN, QR-DQN) or the action probability (PPO, A2C)."""
        x = torch.as_tensor(np.asarray(obs), dtype=torch.float32).reshape(-1, self.model.observation.size)
        with torch.no_grad():
            out = self.net(x)
            if self.model.algorithm == "QR-DQN":
                out = out.view(-1, self.model.n_quantiles, self.model.n_actions).mean(dim=1)
            elif self.model.algorithm in ("PPO", "A2C"):
                out = torch.distributions.Categorical(logits=out).probs
        return out.numpy()

    def act(self, obs: np.ndarray) -> np.ndarray:
        return self.scores(obs).argmax(axis=1).astype(np.int64)

    def margins(self, obs: np.ndarray) -> np.ndarray:
        """How much the greedy action matters in each state: the gap between the best two Q
        values (DQN, QR-DQN) or action probabilities (PPO, A2C)."""
        srt = np.sort(self.scores(obs), axis=1)
        return srt[:, -1] - srt[:, -2]
