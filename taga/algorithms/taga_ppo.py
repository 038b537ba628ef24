"""TagaPPO: rsl-rl PPO with the TAGA objective (paper Sec. 4 and Appendix D).

    L_policy = L_PPO(r~) + c_v L_value - c_e H(pi) + lambda_c L_con + lambda_b L_roi,   r~ = r_env + eta r_AMP

* r_AMP (taga.algorithms.amp) is added to the env reward in ``process_env_step``, before GAE, from the pair
  (s_t, s_{t+1}) of AMP descriptors: s_t is obs["amp"] seen by ``act``; s_{t+1} is obs["amp"] after the step, or,
  for envs reset by that step, ``extras["terminal_amp"]`` (their final state), so no pair straddles a reset. The
  same pairs go to the policy replay buffer. The discriminator (own Adam optimiser) takes one step per PPO
  mini-batch on replay pairs vs reference pairs from the MotionLibrary.
* L_con (taga.algorithms.cmoe) and L_roi (taga.algorithms.roi_loss) are computed from ``actor.last_aux`` of the
  mini-batch forward. Prototypes and terrain encoder are trained by the policy optimiser (one more parameter group,
  the same adaptive learning rate and gradient clipping).
* With symmetry augmentation, L_roi, L_con and the discriminator all see the augmented batch (originals and
  mirrors): the actor's aux outputs and the height scans are row-aligned over all 2B rows; discriminator batches
  are mirrored (reference and policy alike) with taga.common.amp.mirror_amp.
* Multi-process (``multi_gpu_cfg``, taga.distributed; every rank has the same env count): an update on W ranks
  is the update of one process over the union of their rollouts, mini-batch k being the union of the ranks'
  mini-batches k. Gradients of actor, critic, CMoE head and discriminator are averaged (``reduce_parameters``);
  advantages are normalised with the mean / std over all ranks (``compute_returns``, and per mini-batch when
  ``normalize_advantage_per_mini_batch``); the CMoE Sinkhorn balances prototypes over all ranks' rows; the
  observation and AMP normalisers merge all ranks' statistics (rsl-rl's EmpiricalNormalization all-reduces
  counts, means and variances when a process group is initialised); the KL is the mean over ranks and is
  broadcast from rank 0, so the learning rate and the early stop of ``kl_adapt="update"`` are the same on every
  rank; the discriminator steps only when every rank's replay buffer holds pairs. Logged losses are the means
  over ranks. ``broadcast_parameters`` copies rank 0's models, normalisers, both optimisers' states and the
  learning rate to every rank. Each rank samples its own replay and reference pairs (m per rank).

Config kwargs beyond PPO's: ``amp_cfg`` (AmpCfg dict, None: no AMP), ``cmoe_cfg`` (CmoeCfg dict, None: no L_con),
``roi_loss_coef`` (lambda_b), ``roi_margin`` (m). rsl-rl's inherited ``construct_algorithm`` passes them through.
"""

from __future__ import annotations

from collections import defaultdict
from itertools import chain

import torch
import torch.nn as nn
from rsl_rl.algorithms import PPO
from rsl_rl.models import MLPModel
from rsl_rl.storage import RolloutStorage
from rsl_rl.utils import reduce_gradients_in_buckets

from taga.algorithms.amp import AmpCfg, AmpDiscriminator, ReplayBuffer
from taga.algorithms.cmoe import CmoeCfg, CmoeHead
from taga.algorithms.motion import MotionLibrary
from taga.algorithms.ppo import KL_ADAPT_MODES, KL_STOP, KlTrace, adapted_lr
from taga.algorithms.roi_loss import ROI_MARGIN, roi_boundary_loss
from taga.common.amp import AMP_DIM, mirror_amp
from taga.distributed import broadcast_object, global_mean_std


class TagaPPO(PPO):
    """PPO + AMP style reward + CMoE contrastive loss + gaze boundary loss (+ rsl-rl symmetry augmentation)."""

    def __init__(
        self,
        actor: MLPModel,
        critic: MLPModel,
        storage: RolloutStorage,
        amp_cfg: dict | AmpCfg | None = None,
        cmoe_cfg: dict | CmoeCfg | None = None,
        roi_loss_coef: float = 1.0,
        roi_margin: float = ROI_MARGIN,
        motion_library: MotionLibrary | None = None,
        rnd_cfg: dict | None = None,
        kl_adapt: str = "minibatch",
        perception_lr_scale: float = 1.0,
        **ppo_kwargs,
    ) -> None:
        """Args beyond rsl-rl PPO's:
            amp_cfg: AmpCfg (or its dict); None disables AMP (the --no-amp variant).
            cmoe_cfg: CmoeCfg (or its dict); None disables L_con.
            roi_loss_coef: lambda_b; L_roi is skipped when 0 or when the actor has no gaze (``has_gaze`` False).
            roi_margin: the boundary margin m of L_roi.
            motion_library: ready reference motion (tests); None loads ``amp_cfg["motion_dir"]`` or the default set.
            kl_adapt: "minibatch" (rsl-rl) or "update": when the adaptive schedule adapts (taga.algorithms.ppo).
            perception_lr_scale: the actor's perception path (``actor.perception_parameters()``) steps at this
                multiple of the learning rate, in an optimiser group of its own; 1.0 keeps rsl-rl's layout.
                Checkpoints hold the optimiser state in rsl-rl's layout either way (``save`` / ``load``).
        """
        if rnd_cfg:
            raise ValueError("TagaPPO does not support RND (rnd_cfg must be None)")
        if actor.is_recurrent or critic.is_recurrent:
            raise ValueError("TagaPPO supports feed-forward actor and critic only")
        super().__init__(actor, critic, storage, rnd_cfg=None, **ppo_kwargs)
        self.kl_trace = KlTrace()
        """KL of every mini-batch and the learning rate over the update (logged as kl_* and lr_*)."""
        if kl_adapt not in KL_ADAPT_MODES:
            raise ValueError(f"kl_adapt must be one of {KL_ADAPT_MODES}, got '{kl_adapt}'")
        self.kl_adapt = kl_adapt
        """When the adaptive schedule adapts the rate: after every mini-batch (rsl-rl) or once per update."""
        groups = dict(storage.observations.items())

        # Gaze boundary loss
        self.roi_loss_coef = float(roi_loss_coef)
        self.roi_margin = float(roi_margin)
        self.use_roi_loss = self.roi_loss_coef > 0 and bool(getattr(actor, "has_gaze", False))

        # CMoE contrastive loss: prototypes and terrain encoder, trained with the policy optimiser
        self.cmoe_cfg = CmoeCfg.from_dict(cmoe_cfg) if cmoe_cfg is not None else None
        self.cmoe: CmoeHead | None = None
        if self.cmoe_cfg is not None:
            embed_dim = self.cmoe_cfg.embed_dim or getattr(actor, "gate_embed_dim", None)
            if embed_dim is None:
                raise ValueError("cmoe_cfg is set but the actor has no gate_embed_dim (and cmoe_cfg.embed_dim is None)")
            scan = groups.get(self.cmoe_cfg.scan_group)
            if scan is None:
                raise ValueError(f"cmoe_cfg needs observation group {self.cmoe_cfg.scan_group!r}; env has {sorted(groups)}")
            self.cmoe = CmoeHead(self.cmoe_cfg, int(embed_dim), tuple(scan.shape[2:])).to(self.device)
            self.cmoe.across_ranks = self.is_multi_gpu
            self.optimizer.add_param_group({"params": list(self.cmoe.parameters())})
        self._canonical_params = [p for g in self.optimizer.param_groups for p in g["params"]]
        """The policy optimiser's parameters in rsl-rl's layout (actor + critic, then the CMoE head): the order
        checkpoints store their Adam moments in."""
        self._canonical_sizes = [len(g["params"]) for g in self.optimizer.param_groups]
        self.perception_lr_scale = float(perception_lr_scale)
        if self.perception_lr_scale <= 0:
            raise ValueError(f"perception_lr_scale must be positive, got {perception_lr_scale}")
        if self.perception_lr_scale != 1.0:
            self._split_perception_group(actor)

        # AMP: discriminator (own optimiser), policy replay buffer, reference motion
        self.amp_cfg = AmpCfg.from_dict(amp_cfg) if amp_cfg is not None else None
        self.discriminator: AmpDiscriminator | None = None
        self._disc_skip = False
        """Set by a multi-process update when another rank's replay buffer is empty: no rank steps the discriminator."""
        if self.amp_cfg is not None:
            cfg = self.amp_cfg
            amp = groups.get(cfg.obs_group)
            if amp is None or amp.shape[-1] != AMP_DIM:
                found = "missing" if amp is None else f"shape {tuple(amp.shape[2:])}"
                raise ValueError(f"amp_cfg needs observation group {cfg.obs_group!r} of width {AMP_DIM} ({found})")
            if motion_library is None:
                from taga.algorithms.reference_motion import default_clip_names, default_motion_dir  # noqa: PLC0415

                if cfg.motion_dir is not None:
                    motion = cfg.motion_dir
                else:
                    names = [n for n in default_clip_names() if cfg.default_stand_clip or n != "stand"]
                    motion = [default_motion_dir() / f"{n}.csv" for n in names]
                motion_library = MotionLibrary(motion, csv_fps=cfg.csv_fps, device=self.device)
            self.motion_library = motion_library
            self.discriminator = AmpDiscriminator(AMP_DIM, cfg.hidden_dims, cfg.activation).to(self.device)
            if cfg.mask_static_entries:
                self.discriminator.set_input_mask(motion_library.animated_entries(cfg.static_entry_std))
            self.disc_optimizer = torch.optim.Adam(
                self.discriminator.param_groups(cfg.weight_decay, cfg.logit_weight_decay), lr=cfg.learning_rate
            )
            self.amp_replay = ReplayBuffer(cfg.replay_buffer_size, 2 * AMP_DIM, self.device)
            self._amp_state: torch.Tensor | None = None
            self._amp_reward_sum: torch.Tensor | float = 0.0
            self._amp_reward_steps = 0
            self.amp_gate = 0.0 if cfg.walk_gate is not None else 1.0
            """g of AmpCfg.walk_gate: the style reward's share of eta in this rollout (saved with the checkpoint)."""
            # (walked, commanded) metres of this rollout's ended episodes, for the walk gate
            self._walk_sums = torch.zeros(2, device=self.device)

    # ---------------------------------------------------------------------------------------------- rollout
    def act(self, obs):
        """PPO's act, also recording s_t = obs["amp"] for the style reward."""
        actions = super().act(obs)
        if self.amp_cfg is not None:
            self._amp_state = obs[self.amp_cfg.obs_group].to(self.device).clone()
        return actions

    def process_env_step(self, obs, rewards, dones, extras) -> None:
        """PPO's process_env_step on r~ = r_env + eta g r_AMP (g: the walk gate, ``amp_gate``)."""
        if self.amp_cfg is not None:
            style = self._style_reward(obs, dones, extras)
            rewards = rewards.to(self.device) + (self.amp_cfg.reward_coef * self.amp_gate) * style
            self._record_walking(dones, extras)
        super().process_env_step(obs, rewards, dones, extras)

    def _record_walking(self, dones, extras) -> None:
        """Adds the step's ended episodes' walked and commanded distances (the env's Episode_Distance log means
        times the number of ended episodes) to this rollout's sums for the walk gate."""
        log = extras.get("log", {})
        if self.amp_cfg.walk_gate is None or "Episode_Distance/walked_m" not in log:
            return
        n = dones.to(self.device).view(-1).bool().sum()
        walked = torch.as_tensor(log["Episode_Distance/walked_m"], dtype=torch.float32, device=self.device)
        commanded = torch.as_tensor(log["Episode_Distance/commanded_m"], dtype=torch.float32, device=self.device)
        self._walk_sums += n * torch.stack((walked, commanded))

    def _update_walk_gate(self) -> None:
        """g <- m g + (1 - m) min(1, rho / walk_gate) from this rollout's sums (summed over ranks); unchanged when
        no episode ended or none was commanded to move."""
        cfg = self.amp_cfg
        if cfg.walk_gate is None:
            return
        sums = self._walk_sums.clone()
        if self.is_multi_gpu:
            torch.distributed.all_reduce(sums)
        self._walk_sums.zero_()
        walked, commanded = (float(v) for v in sums)
        if commanded > 0.0:
            target = min(1.0, walked / commanded / cfg.walk_gate)
            m = cfg.walk_gate_momentum
            self.amp_gate = m * self.amp_gate + (1.0 - m) * target

    def _style_reward(self, obs, dones, extras) -> torch.Tensor:
        """r_AMP of the step's pairs (s_t, s_{t+1}); pushes the pairs into the replay buffer."""
        if self._amp_state is None:
            raise RuntimeError("process_env_step called without a preceding act()")
        s_next = obs[self.amp_cfg.obs_group].to(self.device).clone()
        done = dones.to(self.device).view(-1).bool()
        if bool(done.any()):
            if "terminal_amp" not in extras:
                raise KeyError(
                    "AMP needs extras['terminal_amp'] (the AMP descriptor of reset envs' final state) on steps with dones"
                )
            s_next[done] = extras["terminal_amp"].to(self.device)[done]
        pairs = torch.cat((self._amp_state, s_next), dim=-1)
        self._amp_state = None
        # Envs whose physics blew up were reset to the keyframe inside the step: their pair is no transition of
        # the policy, so it earns no style reward and stays out of the replay buffer (the env's reward is 0 too).
        unstable = extras.get("unstable")
        valid = None if unstable is None else ~unstable.to(self.device).view(-1).bool()
        self.amp_replay.push(pairs if valid is None else pairs[valid])
        reward = self.discriminator.style_reward(pairs)
        if valid is not None:
            reward = torch.where(valid, reward, torch.zeros_like(reward))
        self._amp_reward_sum = self._amp_reward_sum + reward.mean()
        self._amp_reward_steps += 1
        return reward

    def compute_returns(self, obs) -> None:
        """PPO's returns and advantages; on several ranks the advantages are normalised with the mean and std of
        all ranks' advantages (rsl-rl normalises each rank's own)."""
        super().compute_returns(obs)
        if self.is_multi_gpu and not self.normalize_advantage_per_mini_batch:
            st = self.storage
            advantages = st.returns - st.values
            mean, std = global_mean_std(advantages)
            st.advantages = (advantages - mean) / (std + 1e-8)

    # ----------------------------------------------------------------------------------------------- update
    def update(self) -> dict[str, float]:
        """Optimisation epochs over the rollout; returns each loss term's mean.

        Mirrors rsl-rl 5.5.1 ``PPO.update`` (feed-forward path, no RND); the TAGA terms enter in
        ``_taga_losses`` (policy loss) and ``_discriminator_loss`` (discriminator), backpropagated together.
        """
        sums: dict[str, torch.Tensor | float] = defaultdict(float)
        num_updates = 0
        if self.discriminator is not None and self.is_multi_gpu:  # the discriminator steps on all ranks or none
            ready = torch.tensor([int(len(self.amp_replay) > 0)], device=self.device)
            torch.distributed.all_reduce(ready, op=torch.distributed.ReduceOp.MIN)
            self._disc_skip = not bool(ready.item())
        for batch in self.storage.mini_batch_generator(self.num_mini_batches, self.num_learning_epochs):
            n = batch.observations.batch_size[0]
            if self.normalize_advantage_per_mini_batch:
                with torch.no_grad():
                    if self.is_multi_gpu:
                        mean, std = global_mean_std(batch.advantages)
                    else:
                        mean, std = batch.advantages.mean(), batch.advantages.std()
                    batch.advantages = (batch.advantages - mean) / (std + 1e-8)
            if self.symmetry:
                self.symmetry.augment_batch(batch, n)

            with torch.amp.autocast(
                device_type=torch.device(self.device).type, enabled=self.use_mixed_precision, dtype=torch.bfloat16
            ):
                self.actor(batch.observations, stochastic_output=True)
                actions_log_prob = self.actor.get_output_log_prob(batch.actions)
                aux_loss, terms = self._taga_losses(batch)  # reads the actor's last_aux of this forward
                values = self.critic(batch.observations)
                distribution_params = tuple(p[:n] for p in self.actor.output_distribution_params)
                entropy = self.actor.output_entropy[:n]
                if self._adaptive:
                    kl = self._adapt_learning_rate(batch.old_distribution_params, distribution_params)
                    if self.kl_adapt == "update" and kl > KL_STOP * self.desired_kl:
                        break  # early stop: this mini-batch is not stepped, the rest of the update is skipped

                ratio = torch.exp(actions_log_prob - torch.squeeze(batch.old_actions_log_prob))
                if ratio.shape[0] > n:
                    # The mirrored rows' ratio is pi(M a | M s) / pi_old(a | s): only where the policy is near
                    # symmetric does it fall inside the clip range, i.e. does the augmentation give a gradient at all
                    # (docs/results.md 2n: at 0.0 the mirror is inert and costs half the update).
                    terms["mirror_in_clip"] = ((ratio[n:].detach() - 1.0).abs() <= self.clip_param).float().mean()
                advantages = torch.squeeze(batch.advantages)
                surrogate = -advantages * ratio
                surrogate_clipped = -advantages * torch.clamp(ratio, 1.0 - self.clip_param, 1.0 + self.clip_param)
                surrogate_loss = torch.max(surrogate, surrogate_clipped).mean()
                if self.use_clipped_value_loss:
                    value_clipped = batch.values + (values - batch.values).clamp(-self.clip_param, self.clip_param)
                    value_loss = torch.max(
                        (values - batch.returns).pow(2), (value_clipped - batch.returns).pow(2)
                    ).mean()
                else:
                    value_loss = (batch.returns - values).pow(2).mean()
                loss = surrogate_loss + self.value_loss_coef * value_loss - self.entropy_coef * entropy.mean() + aux_loss

                if self.symmetry:
                    if self.symmetry.use_mirror_loss or not self.symmetry.use_data_augmentation:
                        symmetry_loss = self.symmetry.compute_loss(self.actor, batch, n)
                        if self.symmetry.use_mirror_loss:
                            loss = loss + self.symmetry.mirror_loss_coeff * symmetry_loss
                    else:
                        # Logging only: the augmented forward above already holds the mirrored rows' action
                        # means, so the metric costs no second actor forward (rsl-rl's compute_loss runs one).
                        with torch.no_grad():
                            mean = self.actor.output_mean
                            _, mirrored = self.symmetry.data_augmentation_func(env=self.symmetry.env, obs=None, actions=mean[:n])
                            symmetry_loss = nn.functional.mse_loss(mean[n:], mirrored[n:])
                    terms["symmetry"] = symmetry_loss.detach()

            disc_loss, disc_terms = self._discriminator_loss(n)
            terms.update(disc_terms)

            self.optimizer.zero_grad()
            if disc_loss is not None:
                self.disc_optimizer.zero_grad()
                loss = loss + disc_loss  # disjoint graphs: one backward fills both models' gradients
            loss.backward()
            if self.is_multi_gpu:
                self.reduce_parameters()
            nn.utils.clip_grad_norm_(self.actor.parameters(), self.max_grad_norm)
            nn.utils.clip_grad_norm_(self.critic.parameters(), self.max_grad_norm)
            if self.cmoe is not None:
                nn.utils.clip_grad_norm_(self.cmoe.parameters(), self.max_grad_norm)
            self.optimizer.step()
            if self.cmoe is not None:
                self.cmoe.normalize_prototypes_()
            if disc_loss is not None:
                self.disc_optimizer.step()

            terms.update(surrogate=surrogate_loss.detach(), value=value_loss.detach(), entropy=entropy.mean().detach())
            for key, value in terms.items():
                sums[key] = sums[key] + value
            num_updates += 1

        obs = self.storage.observations.flatten(0, 1)
        self.actor.update_normalization(obs)
        self.critic.update_normalization(obs)

        if self.is_multi_gpu and sums:  # logged losses: means over ranks (the same keys on every rank)
            keys = list(sums)
            packed = torch.stack([torch.as_tensor(sums[k], dtype=torch.float32, device=self.device).reshape(()) for k in keys])
            torch.distributed.all_reduce(packed)
            sums = dict(zip(keys, (packed / self.gpu_world_size).tolist()))
        loss_dict = {key: float(value) / max(num_updates, 1) for key, value in sums.items()}
        if self.kl_adapt == "update" and self._adaptive:
            self._set_learning_rate(adapted_lr(self.learning_rate, float(self.kl_trace.kls[-1]), self.desired_kl))
        loss_dict.update(self.kl_trace.summary())
        loss_dict["update_fraction"] = num_updates / (self.num_learning_epochs * self.num_mini_batches)
        if self.amp_cfg is not None and self._amp_reward_steps > 0:
            amp_reward = torch.as_tensor(self._amp_reward_sum, dtype=torch.float32, device=self.device) / self._amp_reward_steps
            if self.is_multi_gpu:  # the mean over ranks (every rank ran the same number of steps)
                torch.distributed.all_reduce(amp_reward)
                amp_reward /= self.gpu_world_size
            loss_dict["amp_reward"] = float(amp_reward)
            self._amp_reward_sum, self._amp_reward_steps = 0.0, 0
        if self.amp_cfg is not None:
            self._update_walk_gate()
            loss_dict["amp_gate"] = self.amp_gate
        self.storage.clear()
        return loss_dict

    def _adapt_learning_rate(self, old_params: tuple[torch.Tensor, ...], new_params: tuple[torch.Tensor, ...]) -> float:
        """The mini-batch's KL to the rollout policy (recorded in the trace and returned); rsl-rl's adaptive rule
        is applied to it here with ``kl_adapt="minibatch"``, once after the update with ``"update"``."""
        with torch.inference_mode():
            kl_mean = torch.mean(self.actor.get_kl_divergence(old_params, new_params))
            if self.is_multi_gpu:
                torch.distributed.all_reduce(kl_mean, op=torch.distributed.ReduceOp.SUM)
                kl_mean /= self.gpu_world_size
                # rank 0's value on every rank: the rate and the early stop decide alike on all ranks, whatever
                # the backend's reduction order
                torch.distributed.broadcast(kl_mean, src=0)
            self.kl_trace.record(kl_mean, self.learning_rate)
            if self.kl_adapt == "minibatch":
                self._set_learning_rate(adapted_lr(self.learning_rate, float(kl_mean), self.desired_kl))
            return float(kl_mean)

    @property
    def _adaptive(self) -> bool:
        """The learning rate follows the KL (rsl-rl's "adaptive" schedule with a desired_kl)."""
        return self.desired_kl is not None and self.schedule == "adaptive"

    def _set_learning_rate(self, lr: float) -> None:
        if self.gpu_global_rank == 0:
            self.learning_rate = lr
        if self.is_multi_gpu:
            lr_tensor = torch.tensor(self.learning_rate, device=self.device, dtype=torch.float64)  # the exact float
            torch.distributed.broadcast(lr_tensor, src=0)
            self.learning_rate = lr_tensor.item()
        for param_group in self.optimizer.param_groups:
            param_group["lr"] = self.learning_rate * param_group.get("lr_scale", 1.0)

    # ------------------------------------------------------------------------------- perception step size
    def _split_perception_group(self, actor) -> None:
        """Move the actor's perception parameters into an optimiser group of their own (``lr_scale``)."""
        get = getattr(actor, "perception_parameters", None)
        perception = list(get()) if get is not None else []
        if not perception:
            raise ValueError("perception_lr_scale != 1 needs an actor with perception parameters "
                             "(TagaActor.perception_parameters)")
        ids = {id(p) for p in perception}
        groups = [{"params": [p for p in g["params"] if id(p) not in ids]} for g in self.optimizer.param_groups]
        groups.append({"params": perception, "lr_scale": self.perception_lr_scale})
        self.optimizer = type(self.optimizer)(groups, **self.optimizer.defaults)
        self._set_learning_rate_after_load(self.learning_rate)

    def _canonical_optimizer_state(self) -> dict:
        """The policy optimiser's state dict in rsl-rl's layout (what every checkpoint holds)."""
        sd = self.optimizer.state_dict()
        if len(self.optimizer.param_groups) == len(self._canonical_sizes):
            return sd
        grouped = [p for g in self.optimizer.param_groups for p in g["params"]]
        pos = {id(p): i for i, p in enumerate(self._canonical_params)}
        state = {pos[id(grouped[i])]: s for i, s in sd["state"].items()}
        groups, start = [], 0
        for g, n in zip(sd["param_groups"], self._canonical_sizes):
            hyper = {k: v for k, v in g.items() if k not in ("params", "lr_scale")}
            groups.append({**hyper, "lr": self.learning_rate, "params": list(range(start, start + n))})
            start += n
        return {"state": state, "param_groups": groups}

    def _grouped_optimizer_state(self, canonical: dict) -> dict:
        """A state dict in rsl-rl's layout, re-indexed for this optimiser's groups (the inverse of
        ``_canonical_optimizer_state``)."""
        if len(self.optimizer.param_groups) == len(self._canonical_sizes):
            return canonical
        sizes = [len(g["params"]) for g in canonical["param_groups"]]
        if sizes != self._canonical_sizes:
            raise ValueError(f"the optimizer state has groups of {sizes} parameters, this policy {self._canonical_sizes}")
        flat = [i for g in canonical["param_groups"] for i in g["params"]]
        by_id = dict(zip(flat, self._canonical_params))
        grouped = {id(p): i for i, p in enumerate(p for g in self.optimizer.param_groups for p in g["params"])}
        state = {grouped[id(by_id[i])]: s for i, s in canonical["state"].items()}
        return {"state": state, "param_groups": self.optimizer.state_dict()["param_groups"]}

    def _taga_losses(self, batch: RolloutStorage.Batch) -> tuple[torch.Tensor | float, dict[str, torch.Tensor]]:
        """lambda_b L_roi + lambda_c L_con of the mini-batch (all rows, augmented ones included) and their logs.

        Also logs ``gate_entropy``, the mean entropy of the MoE gate weights (near log N_e: uniform mixtures,
        lower: specialised experts) whenever the actor reports ``gate_weights``.
        """
        loss: torch.Tensor | float = 0.0
        terms: dict[str, torch.Tensor] = {}
        aux = getattr(self._raw_actor, "last_aux", None) or {}
        rows = batch.observations.batch_size[0]

        def take(key: str) -> torch.Tensor:
            if key not in aux:
                raise KeyError(f"TagaPPO needs actor.last_aux[{key!r}] after each forward; got keys {sorted(aux)}")
            if aux[key].shape[0] != rows:
                raise ValueError(f"actor.last_aux[{key!r}] has {aux[key].shape[0]} rows, the batch {rows}")
            return aux[key]

        if self.use_roi_loss:
            roi_loss = roi_boundary_loss(take("roi").float(), self.roi_margin)
            loss = loss + self.roi_loss_coef * roi_loss
            terms["roi"] = roi_loss.detach()
        if self.cmoe is not None:
            con_loss = self.cmoe(take("gate_embedding"), batch.observations[self.cmoe_cfg.scan_group])
            loss = loss + self.cmoe_cfg.loss_coef * con_loss
            terms["con"] = con_loss.detach()
        if "gate_weights" in aux:
            w = aux["gate_weights"].detach().float().clamp_min(1e-12)
            terms["gate_entropy"] = -(w * w.log()).sum(-1).mean()
        return loss, terms

    def _discriminator_loss(self, batch_size: int) -> tuple[torch.Tensor | None, dict[str, torch.Tensor]]:
        """One discriminator mini-batch: replay (policy) pairs vs reference pairs, mirrored too under augmentation."""
        if self.discriminator is None or len(self.amp_replay) == 0 or self._disc_skip:
            return None, {}
        m = self.amp_cfg.batch_size or batch_size
        policy = self.amp_replay.sample(m)
        reference = self.motion_library.sample_amp_pairs(m)
        if self.symmetry is not None and self.symmetry.use_data_augmentation:
            policy = torch.cat((policy, mirror_amp(policy)))
            reference = torch.cat((reference, mirror_amp(reference)))
        self.discriminator.update_normalization(torch.cat((reference, policy)))
        out = self.discriminator.loss(reference, policy, self.amp_cfg.grad_penalty_coef, self.amp_cfg.input_noise_std)
        return out["loss"], {
            "amp_disc": out["disc"].detach(),
            "amp_grad_pen": out["grad_pen"].detach(),
            "disc_acc_policy": out["acc_policy"],
            "disc_acc_expert": out["acc_expert"],
        }

    # ----------------------------------------------------------------------------------- modes, checkpoints
    def _extra_modules(self) -> list[nn.Module]:
        return [m for m in (self.cmoe, self.discriminator) if m is not None]

    def train_mode(self) -> None:
        super().train_mode()
        for m in self._extra_modules():
            m.train()

    def eval_mode(self) -> None:
        super().eval_mode()
        for m in self._extra_modules():
            m.eval()

    def save(self) -> dict:
        """PPO's dict plus the CMoE head, the discriminator and its optimiser, the adaptive learning rate
        (``learning_rate``) and the AMP replay buffer (``amp_replay_state``, see ``replay_state``)."""
        saved = super().save()
        saved["optimizer_state_dict"] = self._canonical_optimizer_state()
        saved["learning_rate"] = float(self.learning_rate)
        if self.cmoe is not None:
            saved["cmoe_state_dict"] = self.cmoe.state_dict()
        if self.discriminator is not None:
            saved["discriminator_state_dict"] = self.discriminator.state_dict()
            saved["disc_optimizer_state_dict"] = self.disc_optimizer.state_dict()
            saved["amp_replay_state"] = self.replay_state()
            saved["amp_gate"] = float(self.amp_gate)
        return saved

    def load(self, loaded_dict: dict, load_cfg: dict | None, strict: bool) -> bool:
        """PPO's load plus the CMoE head, the discriminator, the learning rate and the AMP replay buffer.

        ``load_cfg`` keys "cmoe" and "discriminator": True loads the part (the checkpoint must have it), False skips
        it, and a missing key loads it when the checkpoint has it (so a load_cfg written for rsl-rl's PPO, e.g. for
        stage-2 fine-tuning, keeps the trained prototypes and discriminator). load_cfg None loads everything. The
        discriminator's optimiser state and the adaptive learning rate follow the "optimizer" key; the replay
        buffer follows "amp_replay" (missing: the "optimizer" key). Parts asked for that an older checkpoint lacks
        (learning rate, replay buffer) are listed in ``self.load_notes`` instead of raising.
        """
        if load_cfg is None:
            load_cfg = {"actor": True, "critic": True, "optimizer": True, "iteration": True, "cmoe": True, "discriminator": True}
        self.load_notes: list[str] = []
        """What this load was asked for but the checkpoint did not have (old checkpoints)."""
        if load_cfg.get("optimizer") and "optimizer_state_dict" in loaded_dict:
            try:
                grouped = self._grouped_optimizer_state(loaded_dict["optimizer_state_dict"])
            except ValueError as err:
                raise ValueError(f"cannot load the optimizer state ({err}); was the checkpoint trained with another "
                                 "CMoE setting? Load without the optimizer (load_cfg optimizer=False).") from err
            loaded_dict = {**loaded_dict, "optimizer_state_dict": grouped}
        try:
            load_iteration = super().load(loaded_dict, load_cfg, strict)
        except ValueError as err:
            raise ValueError(
                f"cannot load the optimizer state ({err}); was the checkpoint trained with another CMoE setting? "
                "Load without the optimizer (load_cfg optimizer=False) to fine-tune across variants."
            ) from err

        def wanted(key: str, state_key: str, part: str) -> bool:
            flag = load_cfg.get(key)
            if flag is None:
                return state_key in loaded_dict
            if flag and state_key not in loaded_dict:
                raise KeyError(f"checkpoint has no {state_key!r} (trained without {part}?); set load_cfg {key}=False")
            return bool(flag)

        if load_cfg.get("optimizer"):
            if "learning_rate" in loaded_dict:
                self._set_learning_rate_after_load(float(loaded_dict["learning_rate"]))
            else:
                self.load_notes.append(f"learning_rate (taken from the optimizer's first group: {self.learning_rate:g})")
        if self.cmoe is not None and wanted("cmoe", "cmoe_state_dict", "CMoE"):
            self.cmoe.load_state_dict(loaded_dict["cmoe_state_dict"], strict=strict)
        if self.discriminator is not None and wanted("discriminator", "discriminator_state_dict", "AMP"):
            self.discriminator.load_state_dict(loaded_dict["discriminator_state_dict"], strict=strict)
            if load_cfg.get("optimizer"):
                self.disc_optimizer.load_state_dict(loaded_dict["disc_optimizer_state_dict"])
        if self.discriminator is not None and load_cfg.get("optimizer") and self.amp_cfg.walk_gate is not None:
            if "amp_gate" in loaded_dict:
                self.amp_gate = float(loaded_dict["amp_gate"])
            else:
                self.load_notes.append(f"AMP walk gate (starts at {self.amp_gate:g})")
        if self.discriminator is not None and load_cfg.get("amp_replay", load_cfg.get("optimizer")):
            if loaded_dict.get("amp_replay_state") is not None:
                self.load_replay_state(loaded_dict["amp_replay_state"])
            else:
                self.load_notes.append("AMP replay buffer (refilled by the next rollouts)")
        return load_iteration

    def replay_state(self) -> dict:
        """The AMP replay buffer as tensors and ints: the filled rows (storage order), the write pointer and the
        capacity (at the default 200 000 pairs of 136 float32 values: 108.8 MB when full)."""
        buf = self.amp_replay
        return {"rows": buf.data[: buf.size].detach().cpu().clone(), "ptr": int(buf.ptr), "size": int(buf.size),
                "capacity": int(buf.capacity)}

    def load_replay_state(self, state: dict) -> None:
        """Restore ``replay_state``'s buffer exactly; into a buffer of another capacity the saved pairs go in,
        oldest first, and the newest that fit are kept (noted in ``load_notes``)."""
        buf = self.amp_replay
        rows = state["rows"].to(buf.device)
        if rows.shape != (state["size"], buf.dim):
            raise ValueError(f"AMP replay state has rows {tuple(rows.shape)}, expected ({state['size']}, {buf.dim})")
        buf.data.zero_()
        buf.ptr, buf.size = 0, 0
        if state["capacity"] == buf.capacity:
            buf.data[: state["size"]] = rows
            buf.ptr, buf.size = int(state["ptr"]), int(state["size"])
            return
        order = torch.arange(state["size"]) if state["size"] < state["capacity"] else \
            (state["ptr"] + torch.arange(state["size"])) % state["capacity"]
        buf.push(rows[order.to(buf.device)])
        self.load_notes.append(f"AMP replay buffer order (capacity {state['capacity']} -> {buf.capacity}: "
                               f"the newest {len(buf)} pairs kept)")

    def _set_learning_rate_after_load(self, lr: float) -> None:
        """The checkpoint's adaptive learning rate, into ``learning_rate`` and every policy parameter group."""
        self.learning_rate = lr
        for param_group in self.optimizer.param_groups:
            param_group["lr"] = lr * param_group.get("lr_scale", 1.0)

    # ---------------------------------------------------------------------------------------------- multi-GPU
    def broadcast_parameters(self) -> None:
        """Rank 0's actor, critic, CMoE head and discriminator (parameters and normalisers), both optimisers'
        states and the learning rate, on every rank."""
        super().broadcast_parameters()
        for model in self._extra_modules():
            for tensor in model.state_dict().values():
                torch.distributed.broadcast(tensor, src=0)
        optimizers = [self.optimizer] + ([self.disc_optimizer] if self.discriminator is not None else [])
        states = broadcast_object([opt.state_dict() for opt in optimizers] if self.gpu_global_rank == 0 else None)
        if self.gpu_global_rank != 0:
            for opt, state in zip(optimizers, states):
                opt.load_state_dict(state)
        self._set_learning_rate(self.learning_rate)  # broadcasts rank 0's rate into every parameter group

    def reduce_parameters(self) -> None:
        params = chain(self.actor.parameters(), self.critic.parameters(), *(m.parameters() for m in self._extra_modules()))
        reduce_gradients_in_buckets(params, self.gpu_world_size, self.grad_reduce_bucket_mb)
