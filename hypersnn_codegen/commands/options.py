"""What the subcommands share: the parser that turns argparse's errors into one line, the
bounded whole-number types, and the options several commands take (--seed, --episodes,
--max-steps, --backend, --json, --quiet, MODEL..., --env of the commands that run a
model's episodes), each defined once here. A command states
only its own help text where its meaning differs (--seed is "seed for everything" in train).
"""

from __future__ import annotations

import argparse
import shlex

from hypersnn_codegen.backends.choose import BACKENDS
from hypersnn_codegen.configs import CONFIGS
from hypersnn_codegen.errors import HypersnnError
from hypersnn_codegen.limits import MAX_EPISODES, MAX_SEED, MAX_STEPS

BACKEND_HELP = "who acts: the Python reference (default) or the exported C compiled with gcc"


class Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, exit 2, as for every other user error
        # a subcommand's prog is "hypersnn-codegen verify": main prints the tool's name once
        command = self.prog.partition(" ")[2]
        raise HypersnnError(f"{command}: {message}" if command else message)

    def parse_known_args(self, args=None, namespace=None):
        if args is not None:
            args = self._join_dash_choices(list(args))
        return super().parse_known_args(args, namespace)

    def _join_dash_choices(self, args: list[str]) -> list[str]:
        """'--opt -O2' as '--opt=-O2': argparse takes any value starting with '-' for an
        option, so an option whose choices start with '-' would accept them only after '='."""
        out = []
        i = 0
        while i < len(args):
            if args[i] == "--":
                return out + args[i:]
            action = self._option_string_actions.get(args[i])
            if (action is not None and action.nargs is None and action.choices and i + 1 < len(args)
                    and args[i + 1].startswith("-") and args[i + 1] in action.choices):
                out.append(f"{args[i]}={args[i + 1]}")
                i += 2
                continue
            out.append(args[i])
            i += 1
        return out

    def _get_values(self, action, arg_strings):
        # argparse removes a '--' from an option's values, so --name=-- arrived as [] ("invalid
        # --name []"): an option's single value '--' is kept as the value it is
        if action.option_strings and action.nargs is None and arg_strings == ["--"]:
            value = self._get_value(action, "--")
            self._check_value(action, value)
            return value
        return super()._get_values(action, arg_strings)


def whole(low: int, high: int):
    """An argparse type: a whole number in low..high, the bound stated in its message (the
    same bound the command checks later)."""
    def parse(text: str) -> int:
        shown = text if len(text) <= 40 else text[:40] + "..."  # a 5000-digit number is not echoed
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a whole number in {low}..{high}, got {shown!r}") from None
        if not low <= v <= high:
            raise argparse.ArgumentTypeError(f"expected a whole number in {low}..{high}, got {shown}")
        return v

    parse.__name__ = f"whole number in {low}..{high}"
    return parse


def nonnegative(text: str) -> int:
    """An argparse type: a whole number >= 0, no upper bound (the mcu options)."""
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"expected a number >= 0, got {v}")
    return v


seed_type = whole(0, MAX_SEED)
episodes_type = whole(1, MAX_EPISODES)
steps_type = whole(1, MAX_STEPS)


def add_models(p: argparse.ArgumentParser) -> None:
    p.add_argument("models", nargs="+", metavar="MODEL", help="checkpoints (.pt)")


def add_seed(p: argparse.ArgumentParser, help: str) -> None:
    p.add_argument("--seed", type=seed_type, default=0, help=help)


def add_episodes(p: argparse.ArgumentParser, help: str, default: int = 100, low: int = 1) -> None:
    p.add_argument("--episodes", type=episodes_type if low == 1 else whole(low, MAX_EPISODES),
                   default=default, help=help)


def add_max_steps(p: argparse.ArgumentParser, help: str, default: int | None = None) -> None:
    p.add_argument("--max-steps", type=steps_type, default=default, help=help)


def add_backend(p: argparse.ArgumentParser, help: str | None = BACKEND_HELP) -> None:
    p.add_argument("--backend", choices=BACKENDS, default="reference", help=help)


def add_json(p: argparse.ArgumentParser, help: str, metavar: str | None = None) -> None:
    p.add_argument("--json", default=None, metavar=metavar, help=help)


def add_quiet(p: argparse.ArgumentParser, help: str = "no progress bar") -> None:
    p.add_argument("--quiet", action="store_true", help=help)


def env_help() -> str:
    """The module:EnvId form of --env, as every command's help states it."""
    return ("module:EnvId (imports module, which registers EnvId: your own environment; "
            "module on PYTHONPATH or installed)")


def add_env(p: argparse.ArgumentParser) -> None:
    """--env module:EnvId on a command that runs a model's episodes: the one way a module
    gets imported for a checkpoint (its file names the id only, and is never imported)."""
    p.add_argument("--env", action="append", default=None, metavar="MODULE:ENVID",
                   help="import MODULE first, so that it registers EnvId: needed for a model of your own "
                        "environment (trained with --env MODULE:EnvId); repeat for several")


def use_env(a: argparse.Namespace, models: list[str], runs_episodes: bool = True) -> None:
    """Import each --env module the user typed; then, if the command runs episodes, refuse in
    one line (naming the --env to pass) a control model whose environment is not registered.
    Every model is read (and validated) here, before any work starts."""
    # late: gymnasium and torch take seconds to import, which --help does not need
    from hypersnn_codegen.envs.gym_env import resolve_env, unregistered_hint
    from hypersnn_codegen.envs.problem import is_classifier
    from hypersnn_codegen.model.checkpoint import read

    for text in a.env or []:
        resolve_env(text)
    if not runs_episodes:
        return
    for path in models:
        ck = read(path)
        if not is_classifier(ck["task"]):
            unregistered_hint(ck["task"], ck["metadata"], str(path))


def config_names(annotate: dict[str, str] | None = None) -> str:
    """'mlp-fp32, snn32, ... or snn8-hdc': the --config values, from configs.py (so a new
    configuration is in the help without an edit here); annotate: {name: note after it}."""
    names = [f"{n} ({annotate[n]})" if annotate and n in annotate else n for n in CONFIGS]
    return ", ".join(names[:-1]) + " or " + names[-1] if len(names) > 1 else names[0]


def command_line(a: argparse.Namespace) -> str:
    """The command as typed (shell-quoted), for the metadata and figures that record it."""
    return "hypersnn-codegen " + " ".join(shlex.quote(x) for x in a.argv)
