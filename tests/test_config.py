"""Every option of every config group composes and its component builds; bad overrides are one line.

Options are discovered from the conf/ tree (and Hydra's launcher plugins), so strategies, suites and
agents added later are covered without editing this file.
"""

from __future__ import annotations

import functools
import math
from pathlib import Path
from typing import Any

import helpers
import numpy as np
import pytest
import torch
from hydra.utils import get_object, instantiate
from omegaconf import OmegaConf

from hd.agents.base import DreamerAgent, Spaces
from hd.cli import main as cli_main
from hd.config import CONF_DIR, GROUPS, check_config, compose
from hd.envs import make_env
from hd.envs.base import FLAG_KEYS, UnavailableEnvError
from hd.learner import Learner
from hd.listing import group_options
from hd.overrides import check_overrides
from hd.rundir import CURVE_FIELDS, RunDir
from hd.train import build_agent, spaces_from
from hd.weighting.base import LossWeighting, WeightingError

CPU = torch.device("cpu")


def conf_options(group: str) -> list[str]:
    """Options of a group as files in conf/ (``env`` options are ``<suite>/<task>``)."""
    root = CONF_DIR / group
    return sorted(str(p.relative_to(root).with_suffix("")) for p in root.rglob("*.yaml"))


ENVS, AGENTS, WEIGHTINGS = conf_options("env"), conf_options("agent"), conf_options("weighting")
BUDGETS, LOGGERS = conf_options("budget"), conf_options("logger")
LAUNCHERS = group_options("hydra/launcher")
#: one task per suite present (the first in name order): ``{suite: "suite/task"}``
SUITE_TASKS = {o.split("/")[0]: o for o in reversed(ENVS) if "/" in o}


def task_spaces(env_option: str, *overrides: str) -> Spaces:
    """Spaces of a real env, built the way the trainer builds it."""
    cfg = compose([f"env={env_option}", *overrides])
    env = make_env(OmegaConf.to_container(cfg.env, resolve=True), seed=0)  # type: ignore[arg-type]
    try:
        return spaces_from(env.observation_space, env.action_space)
    finally:
        env.close()


@functools.cache
def cached_spaces(env_option: str, *overrides: str) -> Spaces:
    try:
        return task_spaces(env_option, *overrides)
    except UnavailableEnvError as exc:
        pytest.skip(f"{env_option} is unavailable here: {exc}")


def random_batch(spaces: Spaces, batch: int = 2, length: int = 4, seed: int = 0) -> dict[str, torch.Tensor]:
    return helpers.random_batch(spaces, batch, length, seed)


def assert_one_line(message: str | None) -> str:
    assert message, "expected an error message"
    assert "\n" not in message and "Traceback" not in message, message
    return message


# -- discovery --------------------------------------------------------------------------------------
def test_groups_have_options() -> None:
    assert set(GROUPS) >= {"env", "agent", "weighting", "budget", "logger", "hydra/launcher"}
    for group, options in [("env", ENVS), ("agent", AGENTS), ("weighting", WEIGHTINGS)]:
        assert options, f"no {group} options found in {CONF_DIR / group}"
    assert {"dreamerv3"} <= set(AGENTS) and {"fixed"} <= set(WEIGHTINGS)
    assert {"smoke", "paper"} <= set(BUDGETS) and {"csv", "wandb"} <= set(LOGGERS)
    assert {"basic", "joblib", "submitit_local"} <= set(LAUNCHERS)


@pytest.mark.parametrize("group", ["env", "agent", "weighting", "budget", "logger"])
def test_hydra_sees_every_option_file(group: str) -> None:
    assert set(conf_options(group)) <= set(group_options(group))


@pytest.mark.parametrize(
    "override",
    [f"{g}={o}" for g, options in [("env", ENVS), ("agent", AGENTS), ("weighting", WEIGHTINGS),
                                   ("budget", BUDGETS), ("logger", LOGGERS)] for o in options],
)  # fmt: skip
def test_every_option_composes_and_passes_checks(override: str) -> None:
    cfg = compose([override])
    check_config(cfg)
    for key in ("env", "agent", "weighting", "logger"):
        assert "_target_" in cfg[key], f"{override}: {key} has no _target_"
        get_object(cfg[key]._target_)  # importable


@pytest.mark.parametrize("launcher", LAUNCHERS)
def test_every_launcher_composes(launcher: str) -> None:
    cfg = compose([f"hydra/launcher={launcher}"], return_hydra=True)
    get_object(cfg.hydra.launcher._target_)


def test_default_is_the_quickstart() -> None:
    """`hd train` alone: DreamerV3 + harmonizers on proprio cartpole swingup, sized for 2 CPU cores."""
    cfg = compose()
    assert cfg.env.task == "cartpole_swingup" and cfg.env.obs == "state"
    assert cfg.agent._target_.endswith("DreamerV3") and cfg.weighting._target_.endswith("Harmony")
    assert cfg.agent.size == "xs" and cfg.threads == 1 and cfg.budget.frames == 50_000
    assert cfg.train.train_ratio == 128 and cfg.train.batch_length == 32


def test_quickstart_settings_do_not_leak_into_the_paper_config() -> None:
    cfg = compose(["env=dmc/cartpole_swingup", "env.obs=state"])
    assert cfg.agent.size == "s" and cfg.threads == 0 and cfg.train.train_ratio == 512
    assert cfg.train.batch_length == 64 and cfg.budget.frames == 1_000_000


# -- budgets ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("budget", BUDGETS)
@pytest.mark.parametrize("env", sorted(SUITE_TASKS.values()))
def test_every_budget_with_every_suite(budget: str, env: str) -> None:
    check_config(compose([f"env={env}", f"budget={budget}"]))


@pytest.mark.parametrize("env", sorted(SUITE_TASKS.values()))
def test_paper_budget_is_the_suites(env: str) -> None:
    suite = OmegaConf.load(CONF_DIR / "suite" / f"{env.split('/')[0]}.yaml")
    cfg = compose([f"env={env}", "budget=paper"])
    assert cfg.budget.frames == suite.budget.frames
    assert cfg.train.train_ratio == suite.train.train_ratio


def test_smoke_budget_is_a_full_small_cycle() -> None:
    budget = compose(["budget=smoke"]).budget
    assert budget.frames <= 5000
    assert budget.prefill < budget.eval_every < budget.frames
    assert budget.checkpoint_every < budget.frames and budget.log_every < budget.frames


# -- agents -------------------------------------------------------------------------------------------
def _agent_cases() -> list[tuple[str, str, tuple[str, ...]]]:
    cases = [(agent, env, ()) for agent in AGENTS for env in sorted(SUITE_TASKS.values())]
    cases += [(agent, "dmc/cartpole_swingup", ("env.obs=state",)) for agent in AGENTS]
    return cases


@pytest.mark.parametrize(("agent_name", "env", "env_overrides"), _agent_cases())
def test_every_agent_builds_and_updates_on_real_spaces(
    agent_name: str, env: str, env_overrides: tuple[str, ...]
) -> None:
    spaces = cached_spaces(env, *env_overrides)
    cfg = compose([f"agent={agent_name}", "agent.size=tiny", f"env={env}", *env_overrides])
    torch.manual_seed(0)
    agent, weighting = build_agent(cfg, spaces, CPU)
    assert isinstance(agent, DreamerAgent) and isinstance(weighting, LossWeighting)
    learner = Learner(agent, weighting)
    batch = random_batch(spaces)
    before = [p.detach().clone() for p in agent.world_model_parameters()]
    metrics = learner.update(batch)
    for name in (*agent.weighted_losses, *agent.auxiliary_losses):
        value = float(metrics[f"loss/{name}"])
        assert math.isfinite(value), f"loss/{name} = {value}"
    assert any(not torch.equal(a, p) for a, p in zip(before, agent.world_model_parameters(), strict=True))
    first = {k: v[:, 0] for k, v in batch.items()}
    action, _ = agent.policy(first, agent.initial_policy_state(2), explore=True)
    assert action.shape == (2, spaces.action_dim) and torch.isfinite(action).all()
    action, _ = agent.policy(first, agent.initial_policy_state(2), explore=False)
    if spaces.discrete:
        assert torch.equal(action.sum(-1), torch.ones(2))
    else:  # the mode lies in the action box (explorative samples may leave it; envs clip them)
        assert action.abs().max() <= 1.0 + 1e-6


def test_bfloat16_precision_runs() -> None:
    spaces = cached_spaces("dmc/cartpole_swingup", "env.obs=state")
    cfg = compose(["agent.size=tiny", "agent.precision=bfloat16"])
    agent, weighting = build_agent(cfg, spaces, CPU)
    metrics = Learner(agent, weighting).update(random_batch(spaces))
    assert all(math.isfinite(float(metrics[f"loss/{n}"])) for n in agent.weighted_losses)


def test_dreamerv3_size_presets_match_the_paper() -> None:
    """DreamerV3 (2023) Table B.1: GRU units, CNN multiplier, dense units, MLP layers."""
    from hd.agents.dreamerv3 import SIZES

    table = {"xs": (256, 24, 256, 1), "s": (512, 32, 512, 2), "m": (1024, 48, 640, 3),
             "l": (2048, 64, 768, 4), "xl": (4096, 96, 1024, 5)}  # fmt: skip
    assert "tiny" in SIZES
    for name, (deter, depth, units, layers) in table.items():
        size = SIZES[name]
        assert (size.deter, size.cnn_depth, size.units, size.layers) == (deter, depth, units, layers), name
        assert (size.stoch, size.classes) == (32, 32)


def test_bad_agent_settings_are_one_line_errors() -> None:
    from hd.errors import ConfigError

    spaces = cached_spaces("dmc/cartpole_swingup", "env.obs=state")
    for override, match in [
        ("agent.size=huge", r"agent\.size='huge'.*tiny"),
        ("agent.precision=fp8", "bfloat16"),
    ]:
        with pytest.raises(ConfigError, match=match) as info:
            build_agent(compose([override]), spaces, CPU)
        assert_one_line(str(info.value))


# -- weighting strategies -----------------------------------------------------------------------------
@pytest.mark.parametrize("name", WEIGHTINGS)
def test_every_weighting_combines_real_losses(name: str) -> None:
    spaces = cached_spaces("dmc/cartpole_swingup", "env.obs=state")
    cfg = compose([f"weighting={name}", "agent.size=tiny"])
    torch.manual_seed(0)
    agent, weighting = build_agent(cfg, spaces, CPU)
    weighting_again = instantiate(cfg.weighting, names=agent.weighted_losses)
    assert type(weighting_again) is type(weighting)
    losses = agent.world_model_loss(random_batch(spaces)).losses
    weighted = {n: losses[n] for n in agent.weighted_losses}
    total, info = weighting(weighted, shared=agent.shared_parameters())
    assert total.ndim == 0 and torch.isfinite(total) and total.requires_grad
    assert {f"weight/{n}" for n in agent.weighted_losses} <= set(info)
    for n in agent.weighted_losses:
        assert isinstance(info[f"weight/{n}"], float) and math.isfinite(info[f"weight/{n}"])
    with pytest.raises(WeightingError):
        weighting({n: weighted[n] for n in list(weighted)[:-1]}, shared=agent.shared_parameters())
    metrics = Learner(agent, weighting).update(random_batch(spaces, seed=1))
    assert {f"weight/{n}" for n in agent.weighted_losses} <= set(metrics)


def test_fixed_weighting_uses_the_agents_scales() -> None:
    cfg = compose(["weighting=fixed"])
    weighting = instantiate(cfg.weighting, names=("obs", "reward", "dynamics"))
    losses = {"obs": torch.tensor(2.0), "reward": torch.tensor(3.0), "dynamics": torch.tensor(5.0)}
    total, info = weighting(losses)
    assert info == {"weight/obs": 1.0, "weight/reward": 1.0, "weight/dynamics": 0.6}
    assert float(total) == pytest.approx(2.0 + 3.0 + 0.6 * 5.0)
    cfg = compose(["weighting=fixed", "weighting.w_reward=100"])
    total, info = instantiate(cfg.weighting, names=("obs", "reward", "dynamics"))(losses)
    assert info["weight/reward"] == 100.0 and float(total) == pytest.approx(2.0 + 300.0 + 3.0)
    spaces = cached_spaces("dmc/cartpole_swingup", "env.obs=state")
    with pytest.raises(WeightingError, match=r"weighting\.w_obs=-1") as error:  # as train() builds it
        build_agent(compose(["weighting=fixed", "weighting.w_obs=-1", "agent.size=tiny"]), spaces, CPU)
    assert_one_line(str(error.value))


# -- envs ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("env", sorted(SUITE_TASKS.values()))
def test_one_task_per_suite_builds_through_make_env(env: str) -> None:
    cfg = compose([f"env={env}"])
    config = OmegaConf.to_container(cfg.env, resolve=True)
    assert isinstance(config, dict) and config["suite"] == env.split("/")[0]
    try:
        built = make_env(config, seed=0)  # type: ignore[arg-type]
    except UnavailableEnvError as exc:
        pytest.skip(f"{env} is unavailable here: {exc}")
    try:
        obs, _ = built.reset()
        assert set(FLAG_KEYS) <= set(obs) and ({"image", "state"} & set(obs))
        assert bool(obs["is_first"])
        if "image" in obs:
            assert obs["image"].dtype == np.uint8 and obs["image"].shape == (64, 64, 3)
        assert int(getattr(built, "frames_per_step", 1)) >= 1
    finally:
        built.close()


# -- loggers ------------------------------------------------------------------------------------------
def _logger_cases() -> list[tuple[str, tuple[str, ...]]]:
    cases: list[tuple[str, tuple[str, ...]]] = []
    for name in LOGGERS:
        if "mode" in compose([f"logger={name}"]).logger:
            cases += [(name, ("logger.mode=disabled",)), (name, ("logger.mode=offline",))]
        else:
            cases.append((name, ()))
    return cases


@pytest.mark.parametrize(("name", "overrides"), _logger_cases())
def test_every_logger_writes_the_run_files(
    name: str, overrides: tuple[str, ...], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    for var in ("WANDB_CACHE_DIR", "WANDB_CONFIG_DIR", "WANDB_DATA_DIR", "WANDB_ARTIFACT_DIR"):
        monkeypatch.setenv(var, str(tmp_path / "wandb-home"))
    monkeypatch.setenv("WANDB_SILENT", "true")
    cfg = compose([f"logger={name}", *overrides])
    run = RunDir(tmp_path / "run")
    run.create()
    resolved: Any = OmegaConf.to_container(cfg, resolve=True)
    logger = instantiate(cfg.logger, _partial_=True)(run_dir=run, run_config=resolved)
    logger.log_episode(20, 10, "train", 1.5, 10, None)
    logger.log_metrics({"frame": 20, "update": 1, "loss/obs": 0.5})
    logger.close()
    assert run.curve.read_text().splitlines() == [",".join(CURVE_FIELDS), "20,10,train,1.5,10,"]
    assert run.metrics.read_text().count("\n") == 1
    if "logger.mode=offline" in overrides:
        offline = list((run.path / "wandb").glob("offline-run-*"))
        assert offline and any(p.suffix == ".wandb" and p.stat().st_size > 0 for p in offline[0].iterdir())


# -- the command line ---------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("overrides", "expected"),
    [
        (
            [
                "env=dmc/walker_walk",
                "env.obs=state",
                "agent.size=tiny",
                "weighting=fixed",
                "budget=smoke",
                "seed=3",
            ],
            "runs/dmc/walker_walk-state/dreamerv3-tiny/fixed/smoke/seed3",
        ),
        (
            ["env=dmc/walker_walk", "agent.size=xs", "weighting=fixed", "run_name=lr3e-4", "seed=0"],
            "runs/dmc/walker_walk-pixels/dreamerv3-xs/fixed/paper-lr3e-4/seed0",
        ),
    ],
)
def test_run_directory_is_deterministic_from_the_config(overrides: list[str], expected: str) -> None:
    from hydra.core.hydra_config import HydraConfig

    cfg = compose(overrides, return_hydra=True)
    HydraConfig.instance().set_config(cfg)
    assert cfg.hydra.run.dir == expected


def test_hd_list_shows_every_group_and_option(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli_main(["list"]) == 0
    out = capsys.readouterr().out
    lines = out.splitlines()
    for group in GROUPS:
        assert f"{group}:" in lines, f"group {group} missing from hd list"
    for group, options in [("env", ENVS), ("agent", AGENTS), ("weighting", WEIGHTINGS), ("budget", BUDGETS),
                           ("logger", LOGGERS), ("hydra/launcher", LAUNCHERS)]:  # fmt: skip
        for option in options:
            assert any(line.split()[:1] == [option] for line in lines), f"{group} option {option} missing"
    assert "sweeps (hd sweep NAME):" in lines


@pytest.mark.parametrize("command", ["train", "list", "bench"])
def test_every_command_has_help_with_an_example(command: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert cli_main([command, "--help"]) == 0
    usage, _, rest = capsys.readouterr().out.partition("\n")
    assert usage.startswith(f"usage: hd {command}")
    assert len(rest.split()) > 15, "help should say what the command does"
    assert f"hd {command} " in rest or "hd train " in rest, "help should show an example"


def test_top_level_usage_and_unknown_command(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli_main([]) == 0
    assert "train" in capsys.readouterr().out
    assert cli_main(["fly"]) == 2
    assert_one_line(capsys.readouterr().err.strip())


# -- bad overrides --------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("overrides", "expected"),
    [
        (["env=dmc/walker_fly"], r"unknown env 'dmc/walker_fly'; valid: .*dmc/walker_walk"),
        (["weighting=nope"], r"unknown weighting 'nope'; valid: .*fixed"),
        (["agent=dreamer_v9"], r"unknown agent 'dreamer_v9'; valid: .*dreamerv3"),
        (["agent.no_such_key=1"], r"unknown config key 'agent.no_such_key'.*\+KEY=VALUE"),
        (["seed=[1"], r"malformed override 'seed=\[1'"),
        (["budget"], r"malformed override 'budget'"),
        (["env=3"], r"override"),
        (["--frames"], r"unknown option '--frames'"),
        (["budget.frames=-5"], r"budget.frames=-5 is invalid: must be a positive number"),
        (["budget=smoke", "budget.eval_episodes=0"], r"budget.eval_episodes=0 is invalid"),
        (["budget.prefill=-1"], r"budget.prefill=-1 is invalid"),
        (["train.batch_size=0"], r"train.batch_size=0 is invalid"),
        (["train.replay_capacity=10", "train.batch_length=64"], r"replay_capacity=10 cannot hold"),
    ],
)
def test_bad_overrides_give_one_line(overrides: list[str], expected: str) -> None:
    import re

    message = assert_one_line(check_overrides(overrides))
    assert re.search(expected, message), message


def test_good_overrides_pass() -> None:
    assert check_overrides(["env=dmc/walker_walk", "seed=0,1,2", "-m", "hydra.run.dir=/tmp/x"]) is None
    assert check_overrides(["agent.size=xs", "weighting=fixed", "weighting.w_reward=10", "+note=x"]) is None


def test_cli_reports_bad_override_in_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli_main(["train", "env=dmc/walker_fly", "budget=smoke"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("hd train: unknown env 'dmc/walker_fly'")
    assert_one_line(err)
