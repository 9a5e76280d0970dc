"""A Stable-Baselines3 model as the teacher (training/sb3.py, teacher.load_teacher): models
trained and saved here by SB3 itself (tiny budgets) act exactly as SB3's own predict;
files laid out as SB3 1.x wrote them load; `train --teacher MODEL.zip` converts them end
to end, bit-exact; and every hostile or unsupported file is one line, exit 2, nothing
written, nothing unpickled."""

from __future__ import annotations

import dataclasses
import json
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch

from hypersnn_codegen.commands.cli import main as cli_main
from hypersnn_codegen.envs.tasks import get_task
from hypersnn_codegen.errors import HypersnnError
from hypersnn_codegen.training.budget import QUICK
from hypersnn_codegen.training.sb3 import SB3Teacher, read_model
from hypersnn_codegen.training.teacher import load_teacher

sys.path.insert(0, str(Path(__file__).resolve().parent))
import sb3_files as F  # noqa: E402

CLI = Path(sys.executable).parent / "hypersnn-codegen"
# CartPole with its validation episodes capped short: load_teacher measures the teacher on them
SHORT_CARTPOLE = dataclasses.replace(get_task("CartPole-v1"), eval_max_steps=100)


@pytest.fixture(scope="module")
def sb3(tmp_path_factory):
    """Every SB3 model of these tests, trained once: name -> (path, the loaded SB3 model)."""
    from stable_baselines3 import A2C, DQN, PPO
    from stable_baselines3.common.sb2_compat.rmsprop_tf_like import RMSpropTFLike
    from torch import nn

    d = tmp_path_factory.mktemp("sb3")
    # rl-baselines3-zoo's CartPole DQN settings, on a 2,000-step budget: the greedy action
    # then depends on the state (at SB3's defaults it is one action everywhere for long)
    zoo_dqn = dict(learning_starts=500, learning_rate=2.3e-3, batch_size=64, target_update_interval=10,
                   train_freq=256, gradient_steps=128, exploration_fraction=0.16, exploration_final_eps=0.04)
    specs = {
        "dqn": (DQN, "CartPole-v1", zoo_dqn, 2000),
        "ppo": (PPO, "CartPole-v1", dict(n_steps=256, batch_size=64, n_epochs=2), 512),
        "a2c": (A2C, "CartPole-v1", {}, 500),
        # the zoo's A2C optimizer, a class of SB3's in the pickled policy_kwargs
        "a2c-tflike": (A2C, "CartPole-v1", dict(policy_kwargs=dict(optimizer_class=RMSpropTFLike,
                                                                   optimizer_kwargs=dict(eps=1e-5))), 500),
        "qrdqn": (None, "CartPole-v1", dict(learning_starts=100, policy_kwargs=dict(n_quantiles=10)), 1000),
        # activation and net_arch given: policy_kwargs is then a pickled dict
        "ppo-relu": (PPO, "CartPole-v1", dict(n_steps=128, batch_size=64, n_epochs=1, policy_kwargs=dict(
            activation_fn=nn.ReLU, net_arch=dict(pi=[32, 16], vf=[8]))), 256),
        "dqn-tanh": (DQN, "CartPole-v1", dict(zoo_dqn, policy_kwargs=dict(activation_fn=nn.Tanh, net_arch=[32])),
                     1000),
        "ppo-pendulum": (PPO, "Pendulum-v1", dict(n_steps=64, batch_size=64, n_epochs=1), 64),
    }
    try:  # a test dependency (pyproject's test extra); without it only the QR-DQN case skips
        from sb3_contrib import QRDQN
    except ImportError:
        del specs["qrdqn"]
    else:
        specs["qrdqn"] = (QRDQN, *specs["qrdqn"][1:])
    out = {}
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # small networks: more threads only contend for the shared 2 cores
    try:
        for name, (cls, env, kw, steps) in specs.items():
            model = cls("MlpPolicy", env, seed=0, device="cpu", verbose=0, **kw)
            model.learn(steps)
            path = d / f"{name}.zip"
            model.save(path)
            out[name] = (path, model)
    finally:
        torch.set_num_threads(threads)
    return out


def states(n: int = 4000, seed: int = 0) -> np.ndarray:
    """CartPole states from episodes of random actions, and far wider random ones."""
    import gymnasium as gym

    env = gym.make("CartPole-v1")
    rng = np.random.default_rng(seed)
    seen = []
    obs, _ = env.reset(seed=seed)
    while len(seen) < n // 2:
        seen.append(obs)
        obs, _, term, trunc, _ = env.step(int(rng.integers(2)))
        if term or trunc:
            obs, _ = env.reset()
    wide = rng.normal(0, 1, (n - len(seen), 4)) * [3.0, 4.0, 0.5, 4.0]
    return np.concatenate([np.asarray(seen), wide]).astype(np.float32)


def teacher_of(path: Path) -> SB3Teacher:
    return SB3Teacher(read_model(path.read_bytes(), str(path)))


@pytest.mark.parametrize("name", ["dqn", "ppo", "a2c", "a2c-tflike", "qrdqn", "ppo-relu", "dqn-tanh"])
def test_actions_equal_sb3_predict(sb3, name):
    if name not in sb3:
        pytest.skip("sb3-contrib (QR-DQN) is not installed")
    path, model = sb3[name]
    obs = states()
    teacher = teacher_of(path)
    want, _ = model.predict(obs, deterministic=True)
    got = teacher.act(obs)
    assert got.dtype == np.int64 and np.array_equal(got, want), (got != want).sum()
    assert len(np.unique(want)) == 2  # both actions occur: the comparison can fail
    # the margin is SB3's own Q gap or action-probability gap
    with torch.no_grad():
        x = torch.as_tensor(obs)
        if name.startswith(("ppo", "a2c")):
            score = model.policy.get_distribution(x).distribution.probs.numpy()
        elif name == "qrdqn":
            score = model.policy.quantile_net(x).mean(dim=1).numpy()
        else:
            score = model.q_net(x).numpy()
    srt = np.sort(score, axis=1)
    assert np.array_equal(teacher.margins(obs), srt[:, -1] - srt[:, -2])


def test_what_is_read_from_the_file(sb3):
    reads = {name: read_model(sb3[name][0].read_bytes(), name) for name in ("dqn", "qrdqn", "ppo-relu", "dqn-tanh")
             if name in sb3}
    assert reads["dqn"].description == "SB3 DQN MlpPolicy [64, 64] ReLU"
    if "qrdqn" in reads:
        assert reads["qrdqn"].description == "SB3 QR-DQN MlpPolicy [64, 64] ReLU" and reads["qrdqn"].n_quantiles == 10
    assert reads["ppo-relu"].description == "SB3 PPO MlpPolicy [32, 16] ReLU"
    assert reads["dqn-tanh"].description == "SB3 DQN MlpPolicy [32] Tanh"
    import stable_baselines3

    dqn = reads["dqn"]
    assert dqn.version == stable_baselines3.__version__ and dqn.env_steps == sb3["dqn"][1].num_timesteps and dqn.n_actions == 2
    assert dqn.observation.size == 4 and dqn.observation.low[0] == pytest.approx(-4.8)
    assert np.isinf(dqn.observation.high[1])


def test_files_written_by_sb3_1x_load_and_act_as_their_network(sb3, tmp_path):
    """SB3 1.0's layout (gym's `shape`, FLT_MAX bounds, GLOBAL-opcode class references,
    net_arch [dict(pi, vf)]) around the weights of the models trained here: the actions are
    SB3 2.x's predict on the same weights; a 1.x file with a shared layer (mlp_extractor.
    shared_net, removed in SB3 1.8) and a pickled ReLU acts as its network computed here."""
    big = float(np.finfo(np.float32).max)
    low, high = [-4.8, -big, -0.41887903, -big], [4.8, big, 0.41887903, big]
    obs = states(seed=1)
    for name, algorithm, kwargs, version in (
            ("ppo", "PPO", {"net_arch": [{"pi": [64, 64], "vf": [64, 64]}]}, "1.0"),
            ("a2c", "A2C", {}, "1.0rc1"),
            ("dqn", "DQN", {}, "1.0")):
        path, model = sb3[name]
        old = F.sb3_1x_zip(tmp_path / f"{name}-1.0.zip", algorithm, model.policy.state_dict(), low, high, 2,
                           kwargs, version)
        teacher, stage = load_teacher(str(old), SHORT_CARTPOLE, 0, 0, QUICK)
        assert np.array_equal(teacher.act(obs), model.predict(obs, deterministic=True)[0]), name
        assert stage["sb3_version"] == version and stage["algorithm"] == algorithm

    rng = np.random.default_rng(5)
    layers = {"mlp_extractor.shared_net.0": (16, 4), "mlp_extractor.policy_net.0": (8, 16),
              "mlp_extractor.value_net.0": (8, 16), "action_net": (2, 8), "value_net": (1, 8)}
    state = {}
    for prefix, shape in layers.items():
        state[f"{prefix}.weight"] = torch.as_tensor(rng.normal(0, 0.7, shape), dtype=torch.float32)
        state[f"{prefix}.bias"] = torch.as_tensor(rng.normal(0, 0.3, shape[0]), dtype=torch.float32)
    kwargs = F.serialized("<class 'dict'>", F.dict_pickle({"activation_fn": ("torch.nn.modules.activation", "ReLU")}),
                          activation_fn="<class 'torch.nn.modules.activation.ReLU'>",
                          net_arch=[16, {"pi": [8], "vf": [8]}])
    shared = F.sb3_1x_zip(tmp_path / "shared.zip", "PPO", state, low, high, 2, kwargs, "1.5.0")
    teacher, stage = load_teacher(str(shared), SHORT_CARTPOLE, 0, 0, QUICK)
    assert stage["description"].startswith("SB3 PPO MlpPolicy [16, 8] ReLU from ") and "(SB3 1.5.0)" in stage[
        "description"]
    w = {k: v.double().numpy() for k, v in state.items()}
    h = np.maximum(obs @ w["mlp_extractor.shared_net.0.weight"].T + w["mlp_extractor.shared_net.0.bias"], 0)
    h = np.maximum(h @ w["mlp_extractor.policy_net.0.weight"].T + w["mlp_extractor.policy_net.0.bias"], 0)
    logits = h @ w["action_net.weight"].T + w["action_net.bias"]
    clear = np.abs(logits[:, 0] - logits[:, 1]) > 1e-4  # away from float32 rounding ties
    assert clear.mean() > 0.99 and len(np.unique(logits.argmax(axis=1))) == 2
    assert np.array_equal(teacher.act(obs)[clear], logits.argmax(axis=1)[clear])


def test_the_stage_record_of_an_sb3_teacher(sb3):
    path, _ = sb3["ppo"]
    teacher, stage = load_teacher(str(path), SHORT_CARTPOLE, 0, 0, QUICK)
    import hashlib

    assert stage["name"] == "teacher" and stage["cached"] is True and stage["algorithm"] == "PPO"
    assert stage["sha256"] == hashlib.sha256(path.read_bytes()).hexdigest()
    assert stage["net_arch"] == [64, 64] and stage["env_steps"] == 512
    assert stage["description"] == f"SB3 PPO MlpPolicy [64, 64] Tanh from {path} (SB3 {stage['sb3_version']})"
    assert stage["validation_episodes"] == 2 * QUICK.teacher_validation and stage["reward_mean"] > 0


@pytest.mark.parametrize("name", ["dqn", "ppo"])
def test_convert_an_sb3_model_end_to_end_through_the_cli(sb3, name, tmp_path):
    path, _ = sb3[name]
    out = tmp_path / "p.pt"
    r = subprocess.run([str(CLI), "train", "--env", "CartPole-v1", "--teacher", str(path), "--config", "snn8-hdc",
                        "--quick", "--quiet", "--out", str(out)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert f"teacher: reused {path}" in r.stderr + r.stdout
    meta = torch.load(out, weights_only=True)["metadata"]
    assert meta["teacher_reused"] is True and meta["stages"][0]["algorithm"] == name.upper()
    v = subprocess.run([str(CLI), "verify", str(out), "--json", str(tmp_path / "v.json")], capture_output=True,
                       text=True)
    assert v.returncode == 0, v.stderr
    assert json.loads((tmp_path / "v.json").read_text())["mismatches"] == 0


# --- hostile and unsupported files: each one line, exit 2, nothing written ------------------

def _cli_refuses(teacher: Path, tmp_path: Path, capsys, env: str = "CartPole-v1") -> str:
    out = tmp_path / "out.pt"
    rc = cli_main(["train", "--env", env, "--teacher", str(teacher), "--config", "snn8-hdc", "--quick", "--quiet",
                   "--out", str(out)])
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert rc == 2 and len(lines) == 1, err
    assert not out.exists() and not any(p.name.startswith(".hypersnn-tmp") for p in tmp_path.iterdir())
    return lines[0]


def _set_policy_class(module, name):
    def edit(d):
        d["policy_class"][":serialized:"] = F.class_pickle(module, name)
    return edit


def _last_layer_rows(prefix, rows):
    def edit(sd):
        for part in ("weight", "bias"):
            t = sd[f"{prefix}.{part}"]
            sd[f"{prefix}.{part}"] = torch.cat([t] + [t[:1]] * (rows - t.shape[0]))
    return edit


def _patch_declared_size(raw: bytes, member: str, size: int) -> bytes:
    """The zip `raw` with `member`'s uncompressed size in the central directory set to `size`."""
    end = raw.rindex(b"PK\x05\x06")  # the directory's offset is in the end record (policy.pth holds a zip too)
    at = int.from_bytes(raw[end + 16:end + 20], "little")
    while True:
        assert raw[at:at + 4] == b"PK\x01\x02", "member not found"
        name_len = int.from_bytes(raw[at + 28:at + 30], "little")
        extra = int.from_bytes(raw[at + 30:at + 32], "little") + int.from_bytes(raw[at + 32:at + 34], "little")
        if raw[at + 46:at + 46 + name_len] == member.encode():
            return raw[:at + 24] + size.to_bytes(4, "little") + raw[at + 28:]
        at += 46 + name_len + extra


def _written(path: Path, blob: bytes) -> Path:
    path.write_bytes(blob)
    return path


def _box(d, low):
    d["observation_space"]["low"] = low


HOSTILE = {
    # name: (source model, how to make the file from it (src, dst, marker) -> path, env, expected text)
    "data-malformed-json": ("dqn", lambda s, t, m: F.edited(s, t, replace={"data": b'{"policy_class": {'}), None,
                            "not valid JSON"),
    "data-not-an-object": ("dqn", lambda s, t, m: F.edited(s, t, replace={"data": b"[1, 2]"}), None, "not an object"),
    "data-not-utf8": ("dqn", lambda s, t, m: F.edited(s, t, replace={"data": b"\xff\xfe{"}), None, "not UTF-8"),
    "data-deeply-nested": ("dqn", lambda s, t, m: F.edited(s, t, replace={"data": b"[" * 100000 + b"]" * 100000}),
                           None, "not JSON this reader accepts"),
    "weights-not-net-arch": ("dqn", lambda s, t, m: F.edited(
        s, t, data=lambda d: d.update(policy_kwargs={"net_arch": [32, 32]})), None,
        "hidden widths [64, 64], but net_arch in data asks for [32, 32]"),
    "shapes-do-not-chain": ("dqn", lambda s, t, m: F.edited(
        s, t, state=lambda sd: sd.update({"q_net.q_net.2.weight": torch.zeros(64, 63)})), None,
        "q_net.q_net.2.weight takes 63 inputs, but it follows the 64 outputs"),
    "nan-weight": ("ppo", lambda s, t, m: F.edited(
        s, t, state=lambda sd: sd["action_net.bias"].fill_(float("nan"))), None, "NaN or infinite"),
    "policy-class-pickle-runs-code": ("dqn", lambda s, t, m: F.edited(
        s, t, data=lambda d: d["policy_class"].update({":serialized:": F.trap_b64(m)})), None, "policy class"),
    "policy-pth-names-a-global": ("dqn", lambda s, t, m: F.edited(
        s, t, replace={"policy.pth": F.torch_bytes({"q_net.q_net.0.weight": F.MakeDirectory(m)})}), None,
        "policy.pth's pickle names a Python global"),
    "policy-pth-not-torch": ("dqn", lambda s, t, m: F.edited(s, t, replace={"policy.pth": b"\x80\x02}q\x00."}), None,
                             "not in torch's zip format"),
    "zip-bomb": ("dqn", lambda s, t, m: F.write_zip(t, {**F.members(s), "data": b" " * (20 << 20)},
                                                    zipfile.ZIP_DEFLATED), None, "zip bomb"),
    "huge-declared-member": ("dqn", lambda s, t, m: _written(t, _patch_declared_size(
        s.read_bytes(), "policy.pth", 2**31)), None, "declares 2147483648 bytes"),
    "too-many-members": ("dqn", lambda s, t, m: F.write_zip(t, {**F.members(s), **{f"x{i}": b"" for i in range(80)}}),
                         None, "members in the archive; at most 64"),
    "huge-directory": ("dqn", lambda s, t, m: F.write_zip(t, {**F.members(s), **{
        f"{i:08d}" + "n" * 120: b"" for i in range(9000)}}), None, "zip directory declares"),
    "missing-policy-pth": ("dqn", lambda s, t, m: F.edited(s, t, replace={"policy.pth": None}), None,
                           "no policy.pth"),
    "missing-data": ("dqn", lambda s, t, m: F.edited(s, t, replace={"data": None}), None, "no data"),
    "not-a-zip": ("dqn", lambda s, t, m: _written(t, b"PK\x03\x04" + b"\0" * 100), None,
                  "not a zip archive"),
    "obs-size-not-the-env": ("dqn", lambda s, t, m: shutil.copy(s, t) and t, "Acrobot-v1",
                             "the model observes 4 values, Acrobot-v1 gives (6,)"),
    "obs-bounds-not-the-env": ("dqn", lambda s, t, m: F.edited(
        s, t, data=lambda d: _box(d, "[-2.4 -inf -0.41887903 -inf]")), None, "low[0] is -2.4 in the model, -4.8 in the environment"),
    "action-count-not-the-env": ("dqn", lambda s, t, m: F.edited(
        s, t, data=lambda d: d["action_space"].update(n="3"),
        state=_last_layer_rows("q_net.q_net.4", 3)), None, "the model has 3 actions, CartPole-v1 has 2"),
    "continuous-actions": ("ppo-pendulum", lambda s, t, m: shutil.copy(s, t) and t, None, "continuous actions"),
    "cnn-policy": ("ppo", lambda s, t, m: F.edited(s, t, data=_set_policy_class(
        "stable_baselines3.common.policies", "ActorCriticCnnPolicy")), None, "a CnnPolicy"),
    "multi-input-policy": ("ppo", lambda s, t, m: F.edited(s, t, data=lambda d: (_set_policy_class(
        "stable_baselines3.common.policies", "MultiInputActorCriticPolicy")(d), d["observation_space"].update(
        {":type:": "<class 'gymnasium.spaces.dict.Dict'>"}))), None, "a MultiInputPolicy"),
    "image-observation": ("ppo", lambda s, t, m: F.edited(
        s, t, data=lambda d: d["observation_space"].update(_shape=[3, 64, 64])), None, "only a 1-D Box"),
    "unknown-activation": ("ppo-relu", lambda s, t, m: F.edited(s, t, data=lambda d: d["policy_kwargs"].update({
        "activation_fn": "<class '__main__.Swish'>",
        ":serialized:": F.dict_pickle({"activation_fn": ("__main__", "Swish")})})), None,
        "activation_fn is __main__.Swish"),
    "activation-text-not-its-pickle": ("ppo-relu", lambda s, t, m: F.edited(s, t, data=lambda d: d[
        "policy_kwargs"].update({":serialized:": F.dict_pickle({"activation_fn": ("torch.nn.modules.activation",
                                                                                   "Tanh")})})), None,
        "names activation ReLU but its pickle refers to Tanh"),
    "custom-features-extractor": ("ppo", lambda s, t, m: F.edited(
        s, t, state=lambda sd: sd.update({"features_extractor.cnn.0.weight": torch.zeros(8, 4)})), None,
        "features_extractor.cnn.0.weight"),
    "unknown-policy-kwarg": ("dqn", lambda s, t, m: F.edited(
        s, t, data=lambda d: d.update(policy_kwargs={"dueling": True})), None, "policy_kwargs 'dueling'"),
    "other-actor-critic-algorithm": ("a2c", lambda s, t, m: F.edited(
        s, t, data=lambda d: d.update(batch_size=64)), None, "other than PPO or A2C"),
    "version-not-text": ("dqn", lambda s, t, m: F.edited(s, t, replace={"_stable_baselines3_version": b"\x00" * 30}), None,
                         "_stable_baselines3_version"),
}


@pytest.mark.parametrize("case", list(HOSTILE))
def test_a_hostile_or_unsupported_file_is_one_line_and_nothing_runs(sb3, case, tmp_path, capsys):
    source, make, env, expected = HOSTILE[case]
    marker = tmp_path / "unpickled"
    path = make(sb3[source][0], tmp_path / f"{case}.zip", marker)
    line = _cli_refuses(Path(path), tmp_path, capsys, env or "CartPole-v1")
    assert expected in line, line
    assert not marker.exists()


def test_a_pickle_payload_in_a_skipped_field_never_runs_and_the_file_loads(sb3, tmp_path):
    """A :serialized: payload that creates a directory when unpickled, in a field this reader
    skips (_last_obs) and in one it scans (observation_space): the file loads, nothing ran.
    The payload is real: unpickling it here does create the directory."""
    import base64
    import pickle

    path, model = sb3["dqn"]
    marker = tmp_path / "unpickled"
    payload = F.trap_b64(marker)

    def plant(d):
        d["_last_obs"][":serialized:"] = payload
        d["observation_space"][":serialized:"] = payload

    bad = F.edited(path, tmp_path / "payload.zip", data=plant)
    teacher, stage = load_teacher(str(bad), SHORT_CARTPOLE, 0, 0, QUICK)
    obs = states(500)
    assert np.array_equal(teacher.act(obs), model.predict(obs, deterministic=True)[0])
    assert not marker.exists()
    pickle.loads(base64.b64decode(payload))  # what SB3's own loader would have done
    assert marker.exists()


def test_a_hostile_file_through_the_installed_cli_is_one_line(sb3, tmp_path):
    marker = tmp_path / "unpickled"
    bad = F.edited(sb3["dqn"][0], tmp_path / "bad.zip",
                   data=lambda d: d["policy_class"].update({":serialized:": F.trap_b64(marker)}))
    out = tmp_path / "p.pt"
    r = subprocess.run([str(CLI), "train", "--env", "CartPole-v1", "--teacher", str(bad), "--quick", "--out",
                        str(out)], capture_output=True, text=True)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1 and "policy class" in lines[0], r.stderr
    assert not out.exists() and not marker.exists()


def test_a_hypersnn_teacher_file_is_not_taken_for_an_sb3_model(tmp_path):
    from hypersnn_codegen.training.sb3 import is_sb3_archive

    plain = tmp_path / "plain.pt"
    torch.save({"format": "hypersnn-codegen-teacher", "state_dict": {}}, plain)
    assert not is_sb3_archive(plain.read_bytes(), "plain.pt")
    with pytest.raises(HypersnnError, match="was trained for"):
        load_teacher(str(plain), get_task("CartPole-v1"), 0, 0, QUICK)
