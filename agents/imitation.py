"""Imitation initialisation of the global obstacle-avoidance actor (Sect. 2.2.3, eq. 5).

The chain of the paper: planner expert -> dataset D = {<S, u*>} -> random forest (the learnable
expert pi*_g) -> actor initialised by minimising eq. 5 in its "pi* known" form,

    L_g = 1/K_g sum_i |pi*_g(S_i) - pi_theta(S_i)|^2,

-> DDPG fine-tuning under wind (the trainer). Here:

1. D is collected with the planner expert (:func:`agents.expert.dataset.collect_dataset`, cached; the
   roll-outs spread over the cores).
2. The random forest is fitted on D (:func:`agents.expert.forest.fit_or_load_forest`, cached) when it
   gives the labels (``label_source = "forest"``); its held-out fit is reported (``plmr expert fit``
   reports it for the default, the planner's labels, where the forest is not needed).
3. Behaviour cloning: the actor minimises eq. 5 over D, with pi*(S) = ``label_source`` — the
   planner's own labels u* (default: the planner *is* the expert pi*; the forest is its learnable
   stand-in) or the forest's predictions. The loss is computed on torques normalised by the action
   bounds (u / u_limit), so the 5 N·m wrist counts like the 40 N·m shoulder; we report it in both
   units.
4. DAgger aggregation (Ross et al. 2011; 3 rounds by default): ``dagger_rounds`` rounds, each rolling out the current actor
   (deterministic) for ``dagger_episodes`` episodes while the planner expert labels every visited
   state from the env's true state; the labelled states join D and the actor is trained again.
5. Critic (optional, ``critic_steps > 0``): regressed onto the discounted Monte-Carlo returns of
   the expert's episodes in D at the expert's actions, Q(S, u*) ~ sum_k gamma^k r_k, so DDPG's first
   actor updates do not follow a random critic away from the cloned behaviour. The targets are
   copied into the target networks.

:func:`init_actor_from_expert` is the hook of ``plmr train --init imitation``;
:func:`pretrain_global_actor` is the same on an agent you build yourself (e.g. the Fig. 4b runner).
"""
from __future__ import annotations

import contextlib
import copy
import json
import math
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import torch

from agents.expert.dataset import Dataset, collect_dataset, default_cache_dir, global_env
from agents.expert.forest import fit_or_load_forest
from agents.imitation_config import ForestConfig, ImitationConfig, PlannerConfig  # noqa: F401  (re-exported)
from agents.io import atomic_write_bytes, atomic_write_json, config_hash, manifest
from agents.losses import imitation_loss


def expert_dataset(damper: str, difficulty: str, cfg: ImitationConfig, cache_dir: str | Path, *,
                   workers: int | None = None, progress: Any = None) -> Dataset:
    """D of ``cfg`` for this damper and difficulty: collected once (on ``workers`` processes, see
    :func:`agents.expert.dataset.rollout`), then read from the cache."""
    return collect_dataset(damper, difficulty, cfg.episodes, cfg.data_seed, planner=cfg.planner, cache_dir=cache_dir,
                           action_noise=cfg.action_noise, workers=workers, progress=progress, proximity=cfg.proximity)



def cached_forest_metrics(ds: Dataset, cfg: ImitationConfig, cache_dir: str | Path) -> dict[str, Any] | None:
    """The fit metrics of the forest of ``cfg`` on ``ds`` if it is in the cache (read from its manifest,
    the 77 MB model is not loaded), else None."""
    from agents.expert.forest import forest_path

    meta_path = forest_path(ds.config, cfg.forest, cache_dir).with_suffix(".json")
    try:
        meta = json.loads(meta_path.read_text())
    except (OSError, ValueError):
        return None
    if meta.get("dataset_config_hash") != config_hash(ds.config) or meta.get("config_hash") != config_hash(cfg.forest):
        return None
    return meta.get("metrics")


def eq5_loss(actor: torch.nn.Module, obs: np.ndarray, target: np.ndarray, scale: np.ndarray) -> dict[str, float]:
    """Eq. 5 (pi* known): mean over samples of |pi*(S) - pi_theta(S)|^2, in N·m^2 and normalised units."""
    if len(obs) == 0:
        return {"nm2": float("nan"), "normalised": float("nan")}
    with torch.no_grad():
        pred = actor(torch.as_tensor(obs, dtype=torch.float32)).numpy()
    diff = pred - np.asarray(target, np.float32)
    return {"nm2": float(np.mean(np.sum(diff ** 2, axis=1))),
            "normalised": float(np.mean(np.sum((diff / scale) ** 2, axis=1)))}


def _first_linear(actor: torch.nn.Module) -> torch.nn.Linear:
    return next(m for m in actor.modules() if isinstance(m, torch.nn.Linear))


def behaviour_clone(actor: torch.nn.Module, obs: np.ndarray, target: np.ndarray, *, epochs: int, batch_size: int,
                    lr: float, weight_decay: float = 0.0, seed: int = 0, normalise_inputs: bool = False,
                    min_std: float = 0.01, lr_schedule: str = "constant",
                    weights: np.ndarray | None = None) -> list[float]:
    """Minimise eq. 5 (normalised torques) by Adam; returns the mean loss of every epoch.

    ``weights`` (one per sample, e.g. :func:`clearance_weights`) weight each sample's squared error; None: eq. 5
    as written.

    ``lr_schedule="cosine"`` anneals the learning rate from ``lr`` to 0 over the ``epochs`` passes
    (per mini-batch, ``torch.optim.lr_scheduler.CosineAnnealingLR``).

    With ``normalise_inputs`` the actor is trained on standardised observations ((S - mean) / std,
    std floored at ``min_std``) and the standardisation is then folded exactly into its first layer
    (W <- W / std, b <- b - W mean / std), so the result is the same actor architecture on raw
    observations (what DDPG fine-tunes).
    """
    scale = actor.action_scale.detach()
    bias = actor.action_bias.detach()
    obs = np.asarray(obs, np.float32)
    if normalise_inputs:
        mean = obs.mean(axis=0)
        std = np.maximum(obs.std(axis=0), min_std).astype(np.float32)
        first = _first_linear(actor)
        with torch.no_grad():  # express the current actor in standardised coordinates
            w = first.weight.clone()
            first.bias.add_(w @ torch.as_tensor(mean))
            first.weight.mul_(torch.as_tensor(std))
        losses = behaviour_clone(actor, (obs - mean) / std, target, epochs=epochs, batch_size=batch_size, lr=lr,
                                 weight_decay=weight_decay, seed=seed, lr_schedule=lr_schedule, weights=weights)
        with torch.no_grad():  # fold the standardisation back into the first layer
            first.weight.div_(torch.as_tensor(std))
            first.bias.sub_(first.weight @ torch.as_tensor(mean))
        return losses
    x = torch.as_tensor(obs)
    y = (torch.as_tensor(np.asarray(target, np.float32)) - bias) / scale
    w = None if weights is None else torch.as_tensor(np.asarray(weights, np.float32))
    opt = torch.optim.Adam(actor.parameters(), lr=lr, weight_decay=weight_decay)
    batches = epochs * math.ceil(len(x) / batch_size)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=max(batches, 1)) if lr_schedule == "cosine" else None
    gen = torch.Generator().manual_seed(seed)
    losses = []
    actor.train()
    for _ in range(epochs):
        perm = torch.randperm(len(x), generator=gen)
        total = 0.0
        for k in range(0, len(x), batch_size):
            idx = perm[k:k + batch_size]
            pred = (actor(x[idx]) - bias) / scale
            loss = imitation_loss(pred, y[idx], None if w is None else w[idx])
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            if sched is not None:
                sched.step()
            total += float(loss.detach()) * len(idx)
        losses.append(total / max(len(x), 1))
    actor.eval()
    return losses


def clearance_weights(obs: np.ndarray, cfg: ImitationConfig) -> np.ndarray | None:
    """Eq. 5's sample weights towards tight states: 1 + k (1 - c)^2 with k = ``cfg.clearance_weight`` and c the
    smallest of the arm's 5 sensed clearances (:mod:`sim2d.proximity`, 0..1), normalised to mean 1; where the
    clone's tracking error costs a collision (between two sub-conductors) it is fitted more closely. None when
    ``clearance_weight`` is 0."""
    if cfg.clearance_weight <= 0:
        return None
    if not cfg.proximity:
        raise ValueError(f"imitation.clearance_weight {cfg.clearance_weight}: allowed only with proximity sensing "
                         "(interface = \"bolt\"); set it to 0")
    from sim2d.proximity import PROXIMITY_SIZE

    tight = 1.0 - np.asarray(obs, np.float64)[:, -PROXIMITY_SIZE:-4].min(axis=1)
    w = 1.0 + cfg.clearance_weight * np.clip(tight, 0.0, 1.0) ** 2
    return (w / w.mean()).astype(np.float32)


def mode_seeking_refits(actor: torch.nn.Module, obs: np.ndarray, target: np.ndarray, cfg: ImitationConfig,
                        seed: int) -> list[float]:
    """``cfg.mode_refits`` refits of a cloned ``actor`` towards the labels it already follows (A32).

    The planner's labels are multi-modal: which way round an obstacle its random trees went differs between
    neighbouring states (11 % of the nearest-neighbour pairs of FD-5 low's D from different episodes have
    opposite labels), and eq. 5's squared error averages the two ways into one that can run into the
    obstacle. Each refit redraws the samples (with replacement) with weights
    w = exp(-|mu(S) - u*|^2 / (2 sigma^2)) (normalised torques, mean over joints): the labels of the other mode
    get small weights, and the actor is cloned again on the redrawn set (dagger_epochs, lr / 3); a mean-shift
    step towards the nearer mode. Returns the mean weight of each refit."""
    if cfg.mode_refits <= 0:
        return []
    rng = np.random.default_rng([seed, 41])
    scale = actor.action_scale.detach().numpy()
    bias = actor.action_bias.detach().numpy()
    x = np.asarray(obs, np.float32)
    y = np.asarray(target, np.float32)
    tight = clearance_weights(x, cfg)  # fixed by the states: the same for every refit
    means = []
    for k in range(cfg.mode_refits):
        with torch.no_grad():
            pred = actor(torch.as_tensor(x)).numpy()
        err = np.mean(((pred - bias) / scale - (y - bias) / scale) ** 2, axis=1)
        w = np.exp(-err / (2.0 * cfg.mode_sigma ** 2))
        means.append(float(w.mean()))
        w = w if tight is None else w * tight
        idx = rng.choice(len(x), len(x), p=w / w.sum())
        behaviour_clone(actor, x[idx], y[idx], epochs=cfg.dagger_epochs, batch_size=cfg.batch_size, lr=cfg.lr / 3,
                        weight_decay=cfg.weight_decay, seed=seed + k + 1, normalise_inputs=cfg.normalise_inputs,
                        lr_schedule=cfg.lr_schedule)
    return means


def mc_returns(ds: Dataset, gamma: float) -> np.ndarray:
    """Discounted return from every step to the end of its episode (0 after a truncation)."""
    out = np.zeros(len(ds), np.float32)
    g, last_ep = 0.0, None
    for i in range(len(ds) - 1, -1, -1):
        if ds.episode[i] != last_ep:
            g, last_ep = 0.0, ds.episode[i]
        g = float(ds.rewards[i]) + gamma * g
        out[i] = g
    return out


def pretrain_critic(agent: Any, ds: Dataset, steps: int, *, batch_size: int = 256, seed: int = 0) -> dict[str, float]:
    """Regress the critic onto Monte-Carlo returns of D at the expert's actions; copy into the target."""
    gamma = float(agent.config.gamma)
    x = torch.as_tensor(ds.obs)
    a = torch.as_tensor(ds.executed)
    g = torch.as_tensor(mc_returns(ds, gamma))
    opt = torch.optim.Adam(agent.critic.parameters(), lr=agent.config.critic_lr)
    gen = torch.Generator().manual_seed(seed)
    first = last = float("nan")
    for k in range(steps):
        idx = torch.randint(0, len(x), (min(batch_size, len(x)),), generator=gen)
        loss = torch.mean((agent.critic(x[idx], a[idx]) - g[idx]) ** 2)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        if k == 0:
            first = float(loss.detach())
        last = float(loss.detach())
    agent.critic_target.load_state_dict(agent.critic.state_dict())
    return {"critic_mc_loss_first": first, "critic_mc_loss_last": last, "return_mean": float(g.mean())}


@contextlib.contextmanager
def seeded_torch(seed: int) -> Iterator[None]:
    """Run the block on torch's global RNG seeded with ``seed``, restoring the caller's RNG state after."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        yield


def _dagger_seed(cfg: ImitationConfig, seed: int, round_: int) -> int:
    """Reset seed of the first roll-out of DAgger round ``round_`` (episode i adds i; never an evaluation seed)."""
    return cfg.data_seed + 100_000 * (round_ + 1) + 10_000 * seed


def _dagger_round(actor_policy: Any, damper: str, difficulty: str, cfg: ImitationConfig, seed: int, round_: int,
                  cache_dir: Path, workers: int | None = None) -> Dataset:
    from agents.expert.dataset import DatasetConfig, rollout

    dcfg = DatasetConfig(damper=damper, difficulty=difficulty, episodes=cfg.dagger_episodes,
                         seed=_dagger_seed(cfg, seed, round_), planner=cfg.planner, tag=f"dagger-{round_}",
                         proximity=cfg.proximity)
    return rollout(dcfg, driver=actor_policy, beta=0.0, workers=workers)  # independent episodes: all in parallel


def _keep_best_iterate(actor: torch.nn.Module, iterates: list[tuple[dict, float]], damper: str, difficulty: str,
                       cfg: ImitationConfig, seed: int) -> dict[str, Any]:
    """``dagger_keep = "best"``: load the DAgger iterate with the highest roll-out success into ``actor``.

    ``iterates[k]`` is iterate k (0: after cloning D) with the success of round k's roll-outs, which it
    drove; the last iterate is measured here on ``dagger_episodes`` unlabelled roll-outs seeded as the
    next round's would be (never the evaluation seeds). Ties keep the later iterate.
    """
    from agents.evaluate import evaluate_policy

    last = evaluate_policy(_ActorPolicy(actor), lambda: global_env(damper, difficulty, proximity=cfg.proximity),
                           cfg.dagger_episodes, _dagger_seed(cfg, seed, len(iterates)))
    candidates = iterates + [(copy.deepcopy(actor.state_dict()), float(last["success_rate"]))]
    best = max(range(len(candidates)), key=lambda k: (candidates[k][1], k))
    actor.load_state_dict(candidates[best][0])
    return {"iterate": best, "success": candidates[best][1], "successes": [c[1] for c in candidates]}


class _ActorPolicy:
    def __init__(self, actor: torch.nn.Module) -> None:
        self.actor = actor

    @torch.no_grad()
    def predict(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
        return self.actor(torch.as_tensor(np.asarray(obs, np.float32))[None])[0].numpy()


def pretrain_global_actor(agent: Any, damper: str = "FD-5", difficulty: str = "low", *,
                          imitation: ImitationConfig | None = None, seed: int = 0,
                          cache_dir: str | Path | None = None, reuse: bool = True,
                          log: Any = None, workers: int | None = None, progress: Any = None) -> dict[str, Any]:
    """Initialise ``agent``'s actor (and optionally critic) by imitation; returns an info dict.

    ``agent`` is a :class:`agents.ddpg.DDPG` on ``plmr/GlobalAvoid-v0``'s spaces. The dataset and the
    forest are cached under ``cache_dir/expert`` by config hash; the cloned actor (and critic) too,
    keyed by (imitation config, damper, difficulty, seed, the agent's initial weights' hash), so
    several DDPG seeds of a figure reuse the expensive parts and a repeated call is cheap. The forest
    is fitted only when it gives the labels (``label_source = "forest"``); otherwise the info reports
    its metrics when it is cached and None when not (``plmr expert fit`` reports them). ``workers``:
    processes for the planner's roll-outs (D and DAgger; None: the cores, see
    :func:`agents.expert.dataset.rollout`; the data do not depend on it); ``progress(done, total)`` is
    called after every episode of D.
    """
    torch.set_num_threads(1)
    cfg = imitation or ImitationConfig()
    cache = Path(cache_dir or default_cache_dir())
    say = log or (lambda msg: None)
    t0 = time.perf_counter()
    low = np.asarray(agent.action_space.low, np.float32)
    high = np.asarray(agent.action_space.high, np.float32)
    scale = (high - low) / 2.0
    init_hash = config_hash({k: v.tolist() for k, v in agent.actor.state_dict().items()})
    key = config_hash({"imitation": cfg.model_dump(mode="json"), "damper": damper, "difficulty": difficulty,
                       "seed": seed, "actor_init": init_hash, "critic_steps": cfg.critic_steps})
    result_path = cache / "expert" / f"bc-{key}.pt"
    if reuse and result_path.is_file() and result_path.with_suffix(".json").is_file():
        state = torch.load(result_path, map_location="cpu", weights_only=True)
        agent.actor.load_state_dict(state["actor"])
        agent.actor_target.load_state_dict(state["actor"])
        if state.get("critic") is not None:
            agent.critic.load_state_dict(state["critic"])
            agent.critic_target.load_state_dict(state["critic"])
        info = json.loads(result_path.with_suffix(".json").read_text())["info"]
        info["cached"] = True
        return info

    say(f"imitation: dataset of {cfg.episodes} planner-expert episodes ({damper}, {difficulty})")
    ds = expert_dataset(damper, difficulty, cfg, cache, workers=workers, progress=progress)
    if cfg.label_source == "forest":
        say(f"imitation: {len(ds)} samples, expert success {ds.success_rate:.0%}; fitting the random forest")
        forest = fit_or_load_forest(ds, low, high, cfg.forest, cache_dir=cache)
        forest_metrics = forest.metrics
    else:  # the planner's own labels: the forest is not needed
        say(f"imitation: {len(ds)} samples, expert success {ds.success_rate:.0%}")
        forest, forest_metrics = None, cached_forest_metrics(ds, cfg, cache)
    train, test = ds.split(cfg.holdout, seed) if cfg.holdout > 0 else (np.ones(len(ds), bool), np.zeros(len(ds), bool))

    def labels(obs: np.ndarray, u_star: np.ndarray) -> np.ndarray:
        return forest.predict(obs) if cfg.label_source == "forest" else u_star

    y_all = labels(ds.obs, ds.actions)
    info: dict[str, Any] = {
        "dataset": str(ds.path), "dataset_samples": len(ds), "dataset_expert_success": ds.success_rate,
        "forest_metrics": forest_metrics, "label_source": cfg.label_source,
        "eq5_heldout_before": eq5_loss(agent.actor, ds.obs[test], y_all[test], scale),
    }
    with seeded_torch(seed):
        losses = behaviour_clone(agent.actor, ds.obs[train], y_all[train], epochs=cfg.epochs,
                                 batch_size=cfg.batch_size, lr=cfg.lr, weight_decay=cfg.weight_decay, seed=seed,
                                 normalise_inputs=cfg.normalise_inputs, lr_schedule=cfg.lr_schedule,
                                 weights=clearance_weights(ds.obs[train], cfg))
        mode_seeking_refits(agent.actor, ds.obs[train], y_all[train], cfg, seed)
        info["eq5_heldout_after_bc"] = eq5_loss(agent.actor, ds.obs[test], y_all[test], scale)
        info["bc_train_loss"] = [losses[0], losses[-1]]
        say(f"imitation: eq. 5 held-out loss {info['eq5_heldout_before']['normalised']:.3f} -> "
            f"{info['eq5_heldout_after_bc']['normalised']:.3f} (normalised)")
        obs_agg, y_agg = [ds.obs[train]], [y_all[train]]
        rounds = []
        iterates = []  # (actor state, its roll-out success) of every DAgger iterate, for dagger_keep = "best"
        for r in range(cfg.dagger_rounds):
            part = _dagger_round(_ActorPolicy(agent.actor), damper, difficulty, cfg, seed, r, cache, workers)
            rounds.append({"round": r, "samples": len(part), "actor_success": part.success_rate,
                           "actor_collision": float(np.mean(part.episodes["collision"]))})
            say(f"imitation: DAgger round {r + 1}/{cfg.dagger_rounds}: actor success {part.success_rate:.0%} "
                f"on {cfg.dagger_episodes} episodes, {len(part)} states labelled")
            if cfg.dagger_keep == "best":
                iterates.append((copy.deepcopy(agent.actor.state_dict()), part.success_rate))
            obs_agg.append(part.obs)
            y_agg.append(labels(part.obs, part.actions))
            x_all, y_all_agg = np.concatenate(obs_agg), np.concatenate(y_agg)
            behaviour_clone(agent.actor, x_all, y_all_agg, epochs=cfg.dagger_epochs,
                            batch_size=cfg.batch_size, lr=cfg.lr, weight_decay=cfg.weight_decay, seed=seed + r + 1,
                            normalise_inputs=cfg.normalise_inputs, lr_schedule=cfg.lr_schedule,
                            weights=clearance_weights(x_all, cfg))
            mode_seeking_refits(agent.actor, x_all, y_all_agg, cfg, seed + 100 * (r + 1))
        if iterates:
            info["dagger_kept"] = _keep_best_iterate(agent.actor, iterates, damper, difficulty, cfg, seed)
            say(f"imitation: kept DAgger iterate {info['dagger_kept']['iterate']} "
                f"(roll-out success {info['dagger_kept']['success']:.0%})")
        info["dagger"] = rounds
        info["eq5_heldout_after"] = eq5_loss(agent.actor, ds.obs[test], y_all[test], scale)
        info["aggregated_samples"] = int(sum(len(o) for o in obs_agg))
        if cfg.critic_steps > 0:
            info["critic"] = pretrain_critic(agent, ds, cfg.critic_steps, batch_size=cfg.batch_size, seed=seed)
    agent.actor_target.load_state_dict(agent.actor.state_dict())
    info["wall_time_s"] = time.perf_counter() - t0
    state = {"actor": copy.deepcopy(agent.actor.state_dict()),
             "critic": copy.deepcopy(agent.critic.state_dict()) if cfg.critic_steps > 0 else None}
    import io as _io

    buf = _io.BytesIO()
    torch.save(state, buf)
    atomic_write_bytes(result_path, buf.getvalue())
    atomic_write_json(result_path.with_suffix(".json"), manifest(cfg, seeds=[seed], kind="expert-bc", damper=damper,
                                                                 difficulty=difficulty, info=info))
    info["cached"] = False
    info["bc_checkpoint"] = str(result_path)
    return info


def init_actor_from_expert(agent: Any, config: Any, *, env_factory: Any = None, seed: int = 0,
                           out_dir: str | Path | None = None, imitation: ImitationConfig | None = None,
                           cache_dir: str | Path | None = None, log: Any = None, progress: Any = None) -> dict[str, Any]:
    """``plmr train --policy global --init imitation``: :func:`pretrain_global_actor` for the run's
    damper and difficulty (``config`` is the :class:`agents.run_config.TrainConfig`); the info dict is
    stored in the run's checkpoint metadata and written to ``out_dir/imitation.json``; ``log`` and ``progress``
    go to :func:`pretrain_global_actor`."""
    info = pretrain_global_actor(agent, config.damper, config.difficulty, imitation=imitation, seed=seed,
                                 cache_dir=cache_dir, log=log, progress=progress)
    if out_dir is not None:
        atomic_write_json(Path(out_dir) / "imitation.json", info)
    return info


def cloned_global_actor(damper: str = "FD-5", difficulty: str = "low", *, seed: int = 0,
                        imitation: ImitationConfig | None = None, cache_dir: str | Path | None = None,
                        workers: int | None = None, progress: Any = None) -> tuple[Any, dict[str, Any]]:
    """The global DDPG agent exactly as ``plmr train --policy global --init imitation --seed S`` builds it,
    after behaviour cloning and before any DDPG step: (agent with ``predict``, imitation info).

    The clone is cached like every imitation result, so evaluating it after a training run is cheap.
    """
    from agents.run_config import TrainConfig
    from agents.trainer import build_agent

    env = global_env(damper, difficulty, proximity=(imitation or ImitationConfig()).proximity)
    try:
        agent = build_agent(TrainConfig(policy="global", damper=damper, difficulty=difficulty, seed=seed, steps=1), env)
    finally:
        env.close()
    info = pretrain_global_actor(agent, damper, difficulty, imitation=imitation, seed=seed, cache_dir=cache_dir,
                                 workers=workers, progress=progress)
    return agent, info


def demonstrations(damper: str, difficulty: str, imitation: ImitationConfig | None = None, *,
                   cache_dir: str | Path | None = None) -> list[Any]:
    """D's expert transitions (S, executed u, r, S', terminated) for the replay buffer (E14).

    S' is the next sample of the same episode; a terminal step keeps S' = S (never bootstrapped); the
    last step of a truncated episode has no S' in D and is left out. D comes from the cache.
    """
    from agents.base import Transition

    cfg = imitation or ImitationConfig()
    ds = expert_dataset(damper, difficulty, cfg, cache_dir or default_cache_dir())
    out = []
    for i in range(len(ds)):
        same_next = i + 1 < len(ds) and ds.episode[i + 1] == ds.episode[i]
        if not same_next and not ds.terminated[i]:
            continue
        nxt = ds.obs[i + 1] if same_next else ds.obs[i]
        out.append(Transition(ds.obs[i], ds.executed[i], float(ds.rewards[i]), nxt, bool(ds.terminated[i])))
    return out


def expert_labels(damper: str, difficulty: str, imitation: ImitationConfig | None = None, *,
                  cache_dir: str | Path | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(S, u*) of D (the planner's labels, or the forest's with ``label_source = "forest"``) for the
    behaviour-cloning term of fine-tuning (``[ddpg] bc_alpha``, A17). D and the forest come from the cache."""
    cfg = imitation or ImitationConfig()
    cache = Path(cache_dir or default_cache_dir())
    ds = expert_dataset(damper, difficulty, cfg, cache)
    if cfg.label_source == "forest":
        env = global_env(damper, difficulty, proximity=cfg.proximity)
        low, high = env.action_space.low, env.action_space.high
        env.close()
        return ds.obs, fit_or_load_forest(ds, low, high, cfg.forest, cache_dir=cache).predict(ds.obs)
    return ds.obs, ds.actions
