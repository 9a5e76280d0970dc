"""What a checkpoint's task names, shared by training, evaluation and the targets: a control
task (a Gymnasium id, run for episodes up to a step cap) or a classifier ("classify:NAME",
scored on its data set's test set, in percent correct).

The default cap is the paper's for a preset task (tasks.py), not Gymnasium's; for any other
environment the one its checkpoint recorded at training. One accuracy
formula (percent_correct) serves every command, so train-classifier's metadata, evaluate,
verify and report give equal floats.
"""

from __future__ import annotations

import numpy as np

from hypersnn_codegen.envs.datasets import INTERFACES, load
from hypersnn_codegen.envs.interface import Interface, generic
from hypersnn_codegen.envs.rollout import registered_spec
from hypersnn_codegen.envs.tasks import DEFAULT_MAX_STEPS, TASKS
from hypersnn_codegen.errors import HypersnnError

CLASSIFIER_PREFIX = "classify:"  # a classifier checkpoint's task: "classify:" + data set name


def default_max_steps(env_id: str, metadata: dict | None = None) -> int:
    """The episode cap of a control task: the one its checkpoint's metadata records
    (`metadata`: a validated checkpoint's; a task that is not a preset records its cap at
    training, tasks.settings_metadata), else the paper's for a preset, else Gymnasium's
    max_episode_steps, else tasks.DEFAULT_MAX_STEPS."""
    settings = (metadata or {}).get("task_settings")
    if isinstance(settings, dict) and "eval_max_steps" in settings:
        return int(settings["eval_max_steps"])
    if env_id in TASKS:
        return TASKS[env_id].eval_max_steps
    return int(registered_spec(env_id).max_episode_steps or DEFAULT_MAX_STEPS)


def is_classifier(task: str) -> bool:
    """Whether a checkpoint's task names a data set ("classify:NAME") rather than a
    Gymnasium environment."""
    return task.startswith(CLASSIFIER_PREFIX)


def classifier_data(ck: dict, data: str | None = None, where: str = "model"):
    """The data set a classifier checkpoint was trained on (its metadata's source), or
    `data`; refused when its feature or class count differs from the model's."""
    spec = data or ck.get("metadata", {}).get("data")
    if not isinstance(spec, str) or not spec:
        raise HypersnnError(f"{where}: the checkpoint names no data source; give --data SOURCE")
    ds = load(spec)
    arch = ck["architecture"]
    if ds.n_features != arch["n_inputs"] or ds.n_classes != arch["n_actions"]:
        raise HypersnnError(f"{where}: data source {spec!r} has {ds.n_features} features and {ds.n_classes} "
                            f"classes; the model takes {arch['n_inputs']} inputs and has {arch['n_actions']} classes")
    return ds


def percent_correct(y_true: np.ndarray, y_pred: np.ndarray) -> float:
    """Accuracy in percent, as 100 * correct / total: the one formula every command uses."""
    correct = int(np.count_nonzero(np.asarray(y_pred) == np.asarray(y_true)))
    return 100.0 * correct / len(y_true) if len(y_true) else 0.0


def accuracy(predict, x: np.ndarray, y: np.ndarray) -> float:
    """Percentage of samples `predict` classifies correctly."""
    return percent_correct(y, predict(x))


def confusion_matrix(y_true: np.ndarray, y_pred: np.ndarray, n_classes: int) -> np.ndarray:
    """counts[true class, predicted class]."""
    m = np.zeros((n_classes, n_classes), dtype=np.int64)
    np.add.at(m, (np.asarray(y_true, dtype=np.int64), np.asarray(y_pred, dtype=np.int64)), 1)
    return m


def interface(task: str, n_inputs: int, n_actions: int) -> Interface:
    """A checkpoint's task in a firmware engineer's terms (envs/interface.py): the preset's
    or the bundled data set's description where it fits the model's shape, else the count
    of the inputs."""
    if is_classifier(task):
        known = INTERFACES.get(task[len(CLASSIFIER_PREFIX):])
    else:
        known = TASKS[task].interface if task in TASKS else None
    return known if known is not None and known.fits(n_inputs, n_actions) else generic(task, n_inputs)
