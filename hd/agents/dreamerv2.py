"""DreamerV2 (Hafner et al. 2021, "Mastering Atari with Discrete World Models"), as in its final public code.

World model: RSSM with 32×32 categorical latents (straight-through samples, no unimix, zero initial
state, LayerNorm GRU), ELU layers without normalisation everywhere else, an unpadded CNN encoder and
decoder (``hd.nets.conv``'s DreamerV2 layout) and MLPs for vectors, all on raw inputs (no symlog).
Unit-variance Gaussian decoders and reward head, Bernoulli discount head with the soft target
γ·(1 − terminal), KL balancing with free nats applied to the batch mean.
Behaviour: imagination of ``horizon`` steps from every posterior state; λ-returns bootstrapped with a
target critic that is a copy of the critic, refreshed every ``target_critic_every`` updates; a
unit-Gaussian critic; dynamics backprop (continuous actions) or REINFORCE with the target critic as
baseline (discrete); entropy bonus; truncated-normal or one-hot actor. Adam with DreamerV2's weight decay.

Loss convention: negative log-likelihoods without the Gaussian constant, i.e. ½·squared error summed over
pixels (or vector dims), as HarmonyDream's DreamerV2 code computes them; the weighting strategies see
these values. Raw losses returned to the weighting: ``obs``, ``reward``, ``dynamics`` (the balanced KL
before its scale β, which is ``loss_scales.dynamics``), plus ``discount`` at a fixed scale.

Where V2 differs from V3 beyond constructor arguments of the shared nets: the value of an imagined state
includes that state's own reward (DreamerV2's indexing, :func:`imagined_targets`); discounts are the
Bernoulli mean (not thresholded) and carry gradients into the λ-return; free nats clip the batch-mean KL;
no return normalisation and no critic regulariser.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from hd.agents.base import Batch, DreamerAgent, PolicyState, Spaces, WorldModelOutput
from hd.agents.common import frozen, imagine, lambda_return
from hd.errors import ConfigError
from hd.nets.conv import UnpaddedConvDecoder, UnpaddedConvEncoder, image_to_float
from hd.nets.dists import OneHotCategorical, TruncatedNormal, unit_normal_nll
from hd.nets.encoder import MultiEncoder
from hd.nets.layers import MLP
from hd.nets.rssm import RSSM, Latent
from hd.optim import ClippedOptimizer, OptimizerSpec
from hd.timing import section

ACT, NORM = "elu", False  # every dense and conv layer except the GRU's LayerNorm
REWARD_TRANSFORMS: dict[str, Callable[[Tensor], Tensor]] = {
    "identity": lambda r: r,
    "tanh": torch.tanh,  # DreamerV2 on Atari
    "sign": torch.sign,
}


@dataclass(frozen=True)
class Size:
    deter: int
    hidden: int  # RSSM hidden layers
    units: int  # MLP width: vector encoder/decoder, heads, actor, critic
    layers: int
    cnn_depth: int
    stoch: int = 32
    classes: int = 32


#: DreamerV2's published architectures (``base`` is its default config, which HarmonyDream's Meta-World
#: and DMC Remastered runs use; ``dmc`` and ``atari`` its per-domain configs), ``tiny`` for tests, and
#: DreamerV3's Table B.1 dimensions under V3's names for like-for-like comparisons.
SIZES: dict[str, Size] = {
    "tiny": Size(deter=64, hidden=64, units=64, layers=1, cnn_depth=8, stoch=8, classes=8),
    "dmc": Size(deter=200, hidden=200, units=400, layers=4, cnn_depth=48),
    "atari": Size(deter=600, hidden=600, units=400, layers=4, cnn_depth=48),
    "base": Size(deter=1024, hidden=1024, units=400, layers=4, cnn_depth=48),
    "xs": Size(deter=256, hidden=256, units=256, layers=1, cnn_depth=24),
    "s": Size(deter=512, hidden=512, units=512, layers=2, cnn_depth=32),
    "m": Size(deter=1024, hidden=640, units=640, layers=3, cnn_depth=48),
    "l": Size(deter=2048, hidden=768, units=768, layers=4, cnn_depth=64),
    "xl": Size(deter=4096, hidden=1024, units=1024, layers=5, cnn_depth=96),
}

DEFAULT_OPT = {"lr": 3e-4, "eps": 1e-5, "clip": 100.0, "weight_decay": 1e-6}
DEFAULT_AC_OPT = {**DEFAULT_OPT, "lr": 8e-5}


def resolve_size(size: str, **overrides: int | None) -> Size:
    """The preset named ``size`` with any non-null field replaced."""
    if size not in SIZES:
        raise ConfigError(f"agent.size={size!r} is not a DreamerV2 preset; valid: {', '.join(SIZES)}")
    return Size(**{**SIZES[size].__dict__, **{k: v for k, v in overrides.items() if v is not None}})


def optimizer_spec(settings: dict[str, float]) -> OptimizerSpec:
    """DreamerV2's optimizer: Adam whose ``weight_decay`` shrinks weights by (1 − wd) before every step,
    independent of the learning rate. torch's AdamW shrinks by (1 − lr·wd), so it is given wd / lr."""
    spec = {**DEFAULT_OPT, **settings}
    return OptimizerSpec(spec["lr"], spec["eps"], spec["clip"], spec["weight_decay"] / spec["lr"])


def kl_balancing(dyn: Tensor, rep: Tensor, balance: float, free_nats: float) -> Tensor:
    """balance·max(mean KL(sg(q)‖p), free) + (1 − balance)·max(mean KL(q‖sg(p)), free).

    ``dyn``/``rep`` are per (batch, time), summed over latents; as in DreamerV2 (``free_avg``) the free
    nats clip the batch mean, not each element."""
    return balance * dyn.mean().clamp_min(free_nats) + (1.0 - balance) * rep.mean().clamp_min(free_nats)


def discount_target(is_terminal: Tensor, gamma: float) -> Tensor:
    """The discount head's soft Bernoulli target γ·(1 − terminal)."""
    return gamma * (1.0 - is_terminal.float())


def imagined_targets(reward: Tensor, value: Tensor, disc: Tensor, lam: float) -> tuple[Tensor, Tensor]:
    """λ-returns and loss weights with DreamerV2's indexing: every input is per imagined state (H+1, N),
    the reward r_t, discount d_t and value v_t all belonging to state t.

        target_t = r_t + d_t·((1 − λ)·v_{t+1} + λ·target_{t+1})  for t < H,  target_H = v_H
        weight_t = Π_{k<t} d_k

    Returns targets (H, N) and weights (H+1, N)."""
    target = lambda_return(reward[:-1], value, disc[:-1], 1.0, lam)
    weight = torch.cumprod(torch.cat([torch.ones_like(disc[:1]), disc[:-1]]), 0)
    return target, weight


class DreamerV2(DreamerAgent):
    auxiliary_losses = {"discount": 1.0}  # noqa: RUF012 - replaced per instance (discount_scale, pred_discount)
    behavior_updates: Tensor  # buffer: behaviour updates so far (target-critic cadence, checkpointed)

    def __init__(
        self,
        spaces: Spaces,
        size: str = "base",
        deter: int | None = None,
        hidden: int | None = None,
        units: int | None = None,
        layers: int | None = None,
        cnn_depth: int | None = None,
        stoch: int | None = None,
        classes: int | None = None,
        kl_balance: float = 0.8,
        free_nats: float = 0.0,
        pred_discount: bool = True,
        discount_scale: float = 1.0,
        clip_rewards: str = "identity",
        model_opt: dict[str, float] | None = None,
        actor_opt: dict[str, float] | None = None,
        critic_opt: dict[str, float] | None = None,
        horizon: int = 15,
        gamma: float = 0.99,
        lam: float = 0.95,
        actor_entropy: float = 1e-4,
        min_std: float = 0.1,
        actor_grad: str = "auto",
        target_critic_every: int = 100,
        precision: str = "float32",
        compile: str | bool = False,
    ) -> None:
        super().__init__(spaces, optimizer_spec(model_opt or DEFAULT_OPT), precision)
        if actor_grad not in ("auto", "backprop", "reinforce"):
            raise ConfigError(f"agent.actor_grad={actor_grad!r}; valid: auto, backprop, reinforce")
        if clip_rewards not in REWARD_TRANSFORMS:
            raise ConfigError(f"agent.clip_rewards={clip_rewards!r}; valid: {', '.join(REWARD_TRANSFORMS)}")
        if not 0.0 <= kl_balance <= 1.0:
            raise ConfigError(f"agent.kl_balance={kl_balance} is invalid: must lie in [0, 1]")
        if target_critic_every < 1:
            raise ConfigError(f"agent.target_critic_every={target_critic_every} is invalid: must be >= 1")
        self.size = dims = resolve_size(
            size, deter=deter, hidden=hidden, units=units, layers=layers, cnn_depth=cnn_depth,
            stoch=stoch, classes=classes,
        )  # fmt: skip
        self.kl_balance, self.free_nats = kl_balance, free_nats
        self.auxiliary_losses = {"discount": discount_scale} if pred_discount else {}
        self.reward_transform = REWARD_TRANSFORMS[clip_rewards]
        self.horizon, self.gamma, self.lam = horizon, gamma, lam
        self.actor_entropy, self.min_std = actor_entropy, min_std
        self.backprop = (not spaces.discrete) if actor_grad == "auto" else actor_grad == "backprop"
        self.target_critic_every = target_critic_every

        if "image" in spaces.obs and tuple(spaces.obs["image"][:2]) != (64, 64):
            height, width, _ = spaces.obs["image"]
            raise ConfigError(
                f"agent=dreamerv2 needs 64×64 images (DreamerV2's CNN layout), got {height}×{width}; "
                "set env.size=[64, 64]"
            )
        image_cnn = None
        if "image" in spaces.obs:
            height, _, channels = spaces.obs["image"]
            image_cnn = UnpaddedConvEncoder(channels, height, dims.cnn_depth, act=ACT)
        state_mlp = None
        if "state" in spaces.obs:
            state_mlp = MLP(spaces.obs["state"][0], None, dims.units, dims.layers, ACT, NORM)
        self.encoder = MultiEncoder(image_cnn, state_mlp, symlog_inputs=False)
        self.rssm = RSSM(
            self.encoder.out_dim, spaces.action_dim, dims.deter, dims.stoch, dims.classes, dims.hidden,
            ACT, NORM, unimix=0.0, learned_initial=False, action_clip=0.0,
        )  # fmt: skip
        feat = self.rssm.feature_dim
        self.image_decoder: UnpaddedConvDecoder | None = None
        self.state_decoder: MLP | None = None
        if "image" in spaces.obs:
            height, _, channels = spaces.obs["image"]
            self.image_decoder = UnpaddedConvDecoder(feat, channels, height, dims.cnn_depth, act=ACT)
        if "state" in spaces.obs:
            self.state_decoder = MLP(feat, spaces.obs["state"][0], dims.units, dims.layers, ACT, NORM)
        self.reward_head = MLP(feat, 1, dims.units, dims.layers, ACT, NORM)
        self.discount_head = MLP(feat, 1, dims.units, dims.layers, ACT, NORM) if pred_discount else None
        actor_out = spaces.action_dim * (1 if spaces.discrete else 2)
        self.actor = MLP(feat, actor_out, dims.units, dims.layers, ACT, NORM)
        self.critic = MLP(feat, 1, dims.units, dims.layers, ACT, NORM)
        self.target_critic = copy.deepcopy(self.critic).requires_grad_(False)
        self.register_buffer("behavior_updates", torch.zeros((), dtype=torch.long))
        self.actor_opt = ClippedOptimizer(
            self.actor.parameters(), optimizer_spec(actor_opt or DEFAULT_AC_OPT)
        )
        self.critic_opt = ClippedOptimizer(
            self.critic.parameters(), optimizer_spec(critic_opt or DEFAULT_AC_OPT)
        )
        self.compile_hot_paths(compile)

    # -- world model ----------------------------------------------------------------------------
    def world_model_modules(self) -> list[nn.Module]:
        heads = [self.image_decoder, self.state_decoder, self.reward_head, self.discount_head]
        return [self.encoder, self.rssm, *[h for h in heads if h is not None]]

    def world_model_loss(self, batch: Batch) -> WorldModelOutput:
        with self.autocast():
            return self._world_model_loss(batch)

    def _world_model_loss(self, batch: Batch) -> WorldModelOutput:
        with section("encoder"):
            embed = self.encoder(batch)
        with section("rssm_observe"):
            post, prior = self.rssm.observe(embed, batch["action"], batch["is_first"])
        with section("decoder_heads"):
            return self._heads_and_losses(batch, post, prior)

    def _heads_and_losses(self, batch: Batch, post: Latent, prior: Latent) -> WorldModelOutput:
        feat = post.features()
        obs_loss = torch.zeros((), device=feat.device)
        if self.image_decoder is not None:
            recon = self.image_decoder(feat.flatten(0, 1)).float()
            obs_loss = (
                obs_loss + unit_normal_nll(recon, image_to_float(batch["image"].flatten(0, 1)), 3).mean()
            )
        if self.state_decoder is not None:
            pred = self.state_decoder(feat).float()
            obs_loss = obs_loss + unit_normal_nll(pred, batch["state"], 1).mean()
        reward = self.reward_head(feat).squeeze(-1).float()
        reward_loss = unit_normal_nll(reward, self.reward_transform(batch["reward"]), 0).mean()
        dyn, rep = self.rssm.kl_terms(post, prior)
        losses = {
            "obs": obs_loss,
            "reward": reward_loss,
            "dynamics": kl_balancing(dyn, rep, self.kl_balance, self.free_nats),
        }
        if self.discount_head is not None:
            logit = self.discount_head(feat).squeeze(-1).float()
            target = discount_target(batch["is_terminal"], self.gamma)
            losses["discount"] = F.binary_cross_entropy_with_logits(logit, target)
        return WorldModelOutput(losses, post, {"wm/kl": rep.mean().detach()})

    def predict_reward(self, feat: Tensor) -> Tensor:
        """The unit Gaussian reward head's mean (of the transformed reward, see ``clip_rewards``)."""
        return self.reward_head(feat).squeeze(-1).float()

    def decode_state(self, feat: Tensor) -> Tensor:
        """The unit Gaussian vector decoder's mean (raw state units: DreamerV2 uses no symlog)."""
        assert self.state_decoder is not None, "decode_state needs a state decoder"
        return self.state_decoder(feat).float()

    def reward_target(self, reward: Tensor) -> Tensor:
        return self.reward_transform(reward)

    # -- behaviour ------------------------------------------------------------------------------
    def action_dist(self, out: Tensor) -> TruncatedNormal | OneHotCategorical:
        out = out.float()
        if self.spaces.discrete:
            return OneHotCategorical(out)
        mean, std = out.chunk(2, -1)
        return TruncatedNormal(mean, std, self.min_std)

    def imagined_discounts(self, feats: Tensor, start_terminal: Tensor) -> Tensor:
        """γ·continue for every imagined state (H+1, N): the discount head's Bernoulli mean after the start
        (γ everywhere without the head), and the replay's γ·(1 − terminal) for the start state itself."""
        first = discount_target(start_terminal, self.gamma)[None]
        if self.discount_head is None:
            return torch.cat([first, torch.full_like(feats[1:, :, 0], self.gamma)])
        return torch.cat([first, torch.sigmoid(self.discount_head(feats[1:]).squeeze(-1).float())])

    def behavior_losses(self, posterior: Latent, batch: Batch) -> tuple[Tensor, Tensor, dict[str, Tensor]]:
        """Actor and critic losses from one imagination rollout (no optimizer step)."""
        start = posterior.detach().flatten()
        world_model = [m for m in (self.rssm, self.reward_head, self.discount_head) if m is not None]
        with frozen(world_model), torch.set_grad_enabled(self.backprop):
            with section("imagination"):
                rollout = imagine(self.rssm, self.actor, self.action_dist, start, self.horizon)
                feats, actions, actor_out = rollout
            with section("behavior_heads"):
                reward = self.reward_head(feats).squeeze(-1).float()
                disc = self.imagined_discounts(feats, batch["is_terminal"].flatten())
                value = self.target_critic(feats).squeeze(-1).float()
                target, weight = imagined_targets(reward, value, disc, self.lam)
        with section("behavior_heads"):
            weight = weight.detach()
            # States 0…H−2 act: their action leads to targets 1…H−1 (the last state only bootstraps).
            if self.backprop:
                dist = self.action_dist(actor_out[:-1])
                objective = target[1:]
            else:
                dist = self.action_dist(self.actor(feats[:-2].detach()))
                advantage = (target[1:] - value[:-2]).detach()
                objective = dist.log_prob(actions[:-1].detach()) * advantage
            entropy = dist.entropy()
            actor_loss = -(weight[:-2] * (objective + self.actor_entropy * entropy)).mean()
            critic = self.critic(feats[:-1].detach()).squeeze(-1).float()
            critic_loss = (weight[:-1] * unit_normal_nll(critic, target.detach(), 0)).mean()
            metrics = {
                "behavior/entropy": entropy.mean().detach(),
                "behavior/return": target[1:].mean().detach(),
                "behavior/value": critic.mean().detach(),
                "behavior/imagined_reward": reward[1:].mean().detach(),
                "behavior/imagined_discount": disc[1:].mean().detach(),
            }
        return actor_loss, critic_loss, metrics

    def train_behavior(self, posterior: Latent, batch: Batch) -> dict[str, Tensor]:
        with self.autocast():
            actor_loss, critic_loss, metrics = self.behavior_losses(posterior, batch)
        actor_norm = self.actor_opt.step(actor_loss)
        critic_norm = self.critic_opt.step(critic_loss)
        self.update_target_critic()
        return {
            "loss/actor": actor_loss.detach(),
            "loss/critic": critic_loss.detach(),
            "grad_norm/actor": actor_norm,
            "grad_norm/critic": critic_norm,
            **metrics,
        }

    @torch.no_grad()
    def update_target_critic(self) -> None:
        """Copy the critic into the target critic at behaviour updates 0, N, 2N, … (DreamerV2's
        ``slow_target_update``, fraction 1), counted after the critic step."""
        if int(self.behavior_updates) % self.target_critic_every == 0:
            self.target_critic.load_state_dict(self.critic.state_dict())
        self.behavior_updates += 1

    def behavior_optimizers(self) -> dict[str, ClippedOptimizer]:
        return {"actor": self.actor_opt, "critic": self.critic_opt}

    # -- acting ---------------------------------------------------------------------------------
    def initial_policy_state(self, batch: int) -> PolicyState:
        device = self.behavior_updates.device
        return self.rssm.initial(batch), torch.zeros(batch, self.spaces.action_dim, device=device)

    @torch.no_grad()
    def policy(self, obs: Batch, state: PolicyState, explore: bool) -> tuple[Tensor, PolicyState]:
        with self.autocast():
            latent, prev_action = state
            embed = self.encoder(obs)
            initial = self.rssm.initial(embed.shape[0])
            post, _ = self.rssm.obs_step(
                latent, prev_action, self.rssm.project_embed(embed), obs["is_first"], initial
            )
            dist = self.action_dist(self.actor(post.features()))
            action = dist.rsample() if explore else dist.mode()
        return action, (post, action)

    def metadata(self) -> dict[str, Any]:
        return {**super().metadata(), "size": self.size.__dict__}
