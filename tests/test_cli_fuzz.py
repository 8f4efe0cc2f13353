"""A property over the CLI's option space (issue 19): whatever a user types, ``plmr`` exits 0 or starts
its work, or exits non-zero with ONE line on stderr and no traceback.

The work itself (training, evaluation, roll-outs, reproduction, benchmarks) is replaced by a sentinel that
stops the command where the real work would begin, so every example only exercises the parsing and the
checks before it, and the property runs in seconds.
"""
from __future__ import annotations

import contextlib
import io
import os
from collections.abc import Iterator
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from plmr_cli.main import main

pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(autouse=True, scope="module")
def _in_a_scratch_folder(tmp_path_factory):
    """Every example runs in a scratch folder: a fuzzed ``--out`` such as ``0`` or ``a=b`` is a valid folder name,
    which the command creates before its work starts (it used to litter the repository root)."""
    here = os.getcwd()
    os.chdir(tmp_path_factory.mktemp("fuzz_cwd"))
    yield
    os.chdir(here)


class _WorkStarts(BaseException):
    """The command got past its checks and would now do real work."""


def _work(*args, **kwargs):
    raise _WorkStarts()


#: (module, attribute) of every function a command hands its real work to
WORK = [
    ("agents.trainer", "build_trainer"), ("agents.evaluate", "evaluate_policy"), ("sim2d.render", "record_episode"),
    ("reproductions.runner", "reproduce"), ("agents.expert.dataset", "collect_dataset"),
    ("agents.expert.forest", "fit_or_load_forest"), ("agents.imitation", "cloned_global_actor"),
    ("sim2d.bench", "run_env_bench"), ("agents.bench", "run_train_bench"),
    ("sim2d", "make_env"),  # scripted, render and expert build their env first
]


@contextlib.contextmanager
def _no_real_work() -> Iterator[None]:
    import importlib

    # import them all before patching any: a module imported under the patch would keep ``_work`` for good
    # where it binds a patched function by name (agents.imitation's ``from agents.expert.dataset import ...``)
    modules = [(importlib.import_module(module_name), attr) for module_name, attr in WORK]
    saved = []
    for module, attr in modules:
        saved.append((module, attr, getattr(module, attr)))
        setattr(module, attr, _work)
    try:
        yield
    finally:
        for module, attr, original in saved:
            setattr(module, attr, original)


def _check(argv: list[str]) -> None:
    err = io.StringIO()
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            code = main(argv)
    except _WorkStarts:
        return
    text = err.getvalue().strip()
    assert "Traceback" not in text, (argv, text)
    if code != 0:
        assert text and len(text.splitlines()) == 1, (argv, code, text)


NUMBERS = st.one_of(
    st.integers(min_value=-10**12, max_value=10**12).map(str),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.sampled_from(["nan", "inf", "-inf", "1e400", "0", "-0", "1", "64", "65", "100001", "0x10", "1_000"]),
)
JUNK = st.one_of(st.text(max_size=12), st.sampled_from(["", " ", "/proc/x.png", "a=b", "global=", "--help", "-"]))
VALUES = st.one_of(NUMBERS, JUNK)

OPTIONS = {
    "train": ["--policy", "--damper", "--difficulty", "--algo", "--steps", "--episodes", "--workers", "--seed",
              "--sub-policy", "--init", "--out", "--config"],
    "evaluate": ["--episodes", "--seed", "--actor"],
    "scripted": ["--policy", "--damper", "--difficulty", "--episodes", "--seed"],
    "render": ["--policy", "--damper", "--difficulty", "--wind", "--seed", "--controller", "--frame", "--max-steps",
               "--every", "--png", "--gif"],
    "reproduce": ["--preset", "--seeds", "--workers", "--out", "--cache"],
    "expert collect": ["--damper", "--difficulty", "--episodes", "--seed", "--action-noise", "--out", "--cache"],
    "expert evaluate": ["--policy", "--episodes", "--seed", "--bc-seed", "--forest", "--out", "--cache"],
    "bench env": ["--steps"],
}
POSITIONAL = {"evaluate": ["{tmp}/missing.pt"], "reproduce": ["all"]}


@st.composite
def command_lines(draw) -> list[str]:
    command = draw(st.sampled_from(sorted(OPTIONS)))
    argv = command.split() + list(POSITIONAL.get(command, []))
    for option in draw(st.lists(st.sampled_from(OPTIONS[command]), max_size=3)):
        argv += [option, draw(VALUES)]
    return argv


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(argv=command_lines())
def test_any_command_line_is_exit_0_or_one_line(argv, tmp_path):
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    with _no_real_work():
        _check(argv)


TOML_VALUES = st.one_of(
    st.integers(min_value=-10**13, max_value=10**13).map(str),
    st.sampled_from(["nan", "inf", "-inf", "1e300", "1e-300", "0.0", "true", '"x"', "[1, 2]", "[0, 99999]", "{}"]),
)
KEYS = {
    "": ["steps", "episodes", "workers", "seed", "eval_every", "eval_episodes", "checkpoint_every", "chunk_size",
         "policy", "algo", "init", "demos", "env_kwargs"],
    "ddpg": ["critic_lr", "actor_lr", "batch_size", "buffer_size", "learning_starts", "l2", "tau", "gamma",
             "grad_threshold", "ou_std", "ou_mean_attraction", "sample_time", "reward_scale", "hidden", "bc_alpha"],
    "dqn": ["lr", "batch_size", "buffer_size", "epsilon", "epsilon_decay", "hidden"],
}


@st.composite
def config_files(draw) -> bytes:
    if draw(st.booleans()) and draw(st.booleans()):
        return draw(st.binary(max_size=64))  # not even text
    lines = ['env_id = "Pendulum-v1"']
    for section in ("", "ddpg", "dqn"):
        keys = draw(st.lists(st.sampled_from(KEYS[section]), max_size=3, unique=True))
        if section and keys:
            lines.append(f"[{section}]")
        lines += [f"{key} = {draw(TOML_VALUES)}" for key in keys]
    return ("\n".join(lines) + "\n").encode()


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(content=config_files())
def test_any_config_file_is_accepted_or_one_line(content, tmp_path):
    cfg = tmp_path / "fuzz.toml"
    cfg.write_bytes(content)
    out = tmp_path / "run"
    with _no_real_work():
        _check(["train", "--config", str(cfg), "--out", str(out)])
    assert not (out / ".plmr.lock").exists()
    assert not Path(out).exists() or not any(Path(out).iterdir())  # refused or stopped before writing
