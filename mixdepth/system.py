"""The LightningModule: frames per training mode -> depth and pose networks -> method loss -> logs."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from functools import partial
from typing import Any

import lightning as L
import torch
from lightning.pytorch.loggers import TensorBoardLogger
from torch import nn

from mixdepth.core.geometry import pose_vec_to_matrix
from mixdepth.core.pose_comparison import pose_errors, with_true_part
from mixdepth.evaluation import mixture_stability, protocol_depth
from mixdepth.evaluation.metrics import edge_entropy, image_metrics_batch
from mixdepth.losses.pose_refinement import refine_pose, with_pose_correction
from mixdepth.losses.yaw_search import search_yaw, with_yaw_offset
from mixdepth.networks import DepthNet, PoseNet, TimmEncoder
from mixdepth.networks.pose import relative_translation_scale
from mixdepth.viz.colormaps import colorize_alpha, colorize_depth, colorize_relative_difference, to_uint8_image

__all__ = ["DepthSystem", "VALID_SOURCE_IDS"]

VALID_SOURCE_IDS = ("-1", "1", "s")


class DepthSystem(L.LightningModule):
    """Self-supervised depth training for modes M (temporal), S (stereo) and MS (both).

    Args:
        encoder: depth encoder.
        decoder: a decoder module, or a factory (e.g. a Hydra ``_partial_``) called as ``decoder(encoder_channels=...,
            encoder_reductions=..., out_channels=method.out_channels)``.
        method: :class:`~mixdepth.methods.MixtureMethod` or :class:`~mixdepth.methods.BaselineMethod`.
        source_ids: source frames, a subset of ``("-1", "1", "s")``.
        pose_net: required when a temporal source (``"-1"`` or ``"1"``) is used.
        optimizer: factory ``optimizer(params)`` (Hydra ``_partial_``); default Adam 1e-4.
        scheduler: factory ``scheduler(optimizer)`` stepped per epoch, or ``None``.
        median_scaling: scale predictions per image to the ground-truth median in validation (monocular models).
        eval_min_depth, eval_max_depth: ground-truth range used in validation.
        num_logged_images: validation images sent to TensorBoard each validation epoch.
        dense_gt: the validation ground truth is dense, so a mixture's ComponentSplit (components straddling each
            ground-truth edge) is logged with its other stability diagnostics.
        oracle_pose: a diagnostic: use the batch's ground-truth poses (synthetic data) instead of the pose network,
            to tell a depth network that cannot learn from a pose network that cannot. ``true``: the whole pose;
            ``"rotation"`` or ``"translation"``: that part from the ground truth, the other from the network;
            ``"speed"``: the network's pose with its translation rescaled to the true length (the motion a
            speedometer gives; the direction and the rotation stay the network's).
        pose_lr_scale: the pose network's learning rate relative to the optimiser's.
        yaw_search: correct each temporal pose by the best yaw offset of a photometric grid search
            (:func:`~mixdepth.losses.yaw_search.search_yaw`, with the current depth, detached) before the loss.
        pose_refinement: then refine each temporal pose by this many damped Gauss-Newton steps of direct image
            alignment at the current depth (:func:`~mixdepth.losses.pose_refinement.refine_pose`, a constant to
            the gradient); 0: off (Monodepth2).
        depth_frozen_steps: train only the pose network for this many first steps (with a warm-started depth
            network, so that a pose network still at its initialisation cannot drag the depth away).
        alpha_start_step: a mixture's ``L_alpha`` weighs 0 before this step, ``model.alpha_weight`` from it on (so
            alpha learns only once the components have moved; 0: from the start, the paper).
        alpha_decoder: ``"shared"`` (the paper: alpha is a channel of the one decoder) or ``"separate"`` (a mixture's
            alpha from a second decoder of the same kind, sharing only the encoder; ``decoder`` must be a factory).
    """

    def __init__(
        self,
        encoder: TimmEncoder,
        decoder: nn.Module | Callable[..., nn.Module],
        method: nn.Module,
        source_ids: Sequence[str] = ("-1", "1"),
        pose_net: PoseNet | None = None,
        optimizer: Callable[..., torch.optim.Optimizer] | None = None,
        scheduler: Callable[..., Any] | None = None,
        median_scaling: bool = True,
        eval_min_depth: float = 1e-3,
        eval_max_depth: float = 80.0,
        num_logged_images: int = 2,
        dense_gt: bool = False,
        oracle_pose: bool | str = False,
        pose_lr_scale: float = 1.0,
        depth_frozen_steps: int = 0,
        yaw_search: bool = False,
        released_rule_steps: int = 0,
        pose_refinement: int = 0,
        alpha_start_step: int = 0,
        alpha_decoder: str = "shared",
    ) -> None:
        super().__init__()
        source_ids = [str(s) for s in source_ids]
        unknown = sorted(set(source_ids) - set(VALID_SOURCE_IDS))
        if not source_ids or unknown:
            raise ValueError(f"source_ids must be a non-empty subset of {VALID_SOURCE_IDS}, got {source_ids}")
        if any(s != "s" for s in source_ids) and pose_net is None:
            raise ValueError(f"source_ids {source_ids} include temporal frames, which need a pose_net")
        if alpha_decoder not in ("shared", "separate"):
            raise ValueError(f"alpha_decoder must be 'shared' or 'separate', got {alpha_decoder!r}")
        separate = alpha_decoder == "separate"
        if separate and (method.out_channels != 5 or isinstance(decoder, nn.Module)):
            raise ValueError("system.alpha_decoder=separate needs model=mixture and a decoder factory (_partial_)")
        alpha_net = None
        if not isinstance(decoder, nn.Module):
            build = partial(decoder, encoder_channels=encoder.channels, encoder_reductions=encoder.reductions)
            decoder = build(out_channels=method.out_channels - int(separate))
            alpha_net = build(out_channels=1) if separate else None
        self.depth_net = DepthNet(encoder, decoder, alpha_net)
        self.pose_net = pose_net if any(s != "s" for s in source_ids) else None
        if self.pose_net is not None and self.pose_net.translation_scale is None:
            start = getattr(method, "output_range", None)
            if start is None or start.init_depth is None:
                raise ValueError("pose_net.translation_scale=null needs a method whose output starts at a depth")
            self.pose_net.translation_scale = relative_translation_scale(start.init_depth)
        if getattr(method, "uses_hint", False) and "s" not in source_ids:
            raise ValueError(
                "depth hints (model.hint_weight > 0 or model.hint_alpha) sweep the stereo partner, but the mode's "
                f"sources are {source_ids}: use mode S or MS, or turn the hints off"
            )
        self.method = method
        self.source_ids = source_ids
        self.optimizer_factory = optimizer
        self.scheduler_factory = scheduler
        self.median_scaling = median_scaling
        self.eval_min_depth, self.eval_max_depth = eval_min_depth, eval_max_depth
        self.num_logged_images = num_logged_images
        self.dense_gt = dense_gt
        if oracle_pose not in ORACLE_POSE_CHOICES:
            raise ValueError(f"oracle_pose must be one of {ORACLE_POSE_CHOICES}, got {oracle_pose!r}")
        self.oracle_pose = oracle_pose
        if not pose_lr_scale > 0:
            raise ValueError(f"pose_lr_scale must be positive, got {pose_lr_scale!r}")
        self.pose_lr_scale = float(pose_lr_scale)
        self.depth_frozen_steps = _check_steps("depth_frozen_steps", depth_frozen_steps)
        self.yaw_search = bool(yaw_search)
        self.pose_refinement = _check_steps("pose_refinement", pose_refinement)
        _check_steps("released_rule_steps", released_rule_steps)
        if released_rule_steps and not (hasattr(method, "selection") and hasattr(method, "gate")):
            raise ValueError("system.released_rule_steps schedules the mixture's selection rule; use model=mixture")
        self.released_rule_steps = released_rule_steps
        self._configured_rule = (getattr(method, "selection", None), getattr(method, "gate", None))
        _check_steps("alpha_start_step", alpha_start_step)
        if alpha_start_step and (getattr(method, "gate", None) != "w" or released_rule_steps):
            raise ValueError(  # alpha is untrained before the start, so nothing may gate by it then
                "system.alpha_start_step needs a mixture gated by w (model=mixture, model.gate=w) and no "
                "system.released_rule_steps"
            )
        self.alpha_start_step, self._configured_alpha_weight = alpha_start_step, getattr(method, "alpha_weight", None)
        # Set by the training task so the checkpoint can rebuild this exact model (see mixdepth.checkpoint).
        self.run_config: dict | None = None
        self.run_provenance: dict | None = None  # what trained it (mixdepth.cli.provenance), if known

    # ----------------------------------------------------------------------------------------------- inference
    def predict_depth(self, image: torch.Tensor, size: tuple[int, int] | None = None) -> dict[str, torch.Tensor]:
        """Depth (and mixture maps) for ``image`` ``(B, 3, H, W)`` in ``[0, 1]``, resized to ``size`` (default
        ``(H, W)``) before the component is selected."""
        outputs = self.depth_net(image)
        return self.method.predict(outputs[0], tuple(size) if size is not None else tuple(image.shape[-2:]), image)

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        """Selected depth ``(B, 1, H, W)`` for ``image`` ``(B, 3, H, W)``."""
        return self.predict_depth(image)["depth"]

    # ------------------------------------------------------------------------------------------------ training
    def source_transforms(self, batch: dict[str, Any]) -> dict[str, torch.Tensor]:
        """``T_src_from_tgt`` for every source: predicted by the pose net for temporal frames (Monodepth2 order:
        the pair is fed in time order and inverted for a preceding frame), the known stereo extrinsics for "s"."""
        inputs = batch["inputs"]
        transforms = {}
        for source in self.source_ids:
            if source == "s":
                if "T_stereo" not in batch:
                    raise KeyError("mode uses the stereo source 's' but the batch has no 'T_stereo'")
                transforms[source] = batch["T_stereo"]
            elif self.oracle_pose is True:
                transforms[source] = self._true_pose(batch, source)
            elif int(source) < 0:
                axisangle, translation = self.pose_net(inputs[source], inputs["0"])
                transforms[source] = pose_vec_to_matrix(axisangle, translation, invert=True)
            else:
                axisangle, translation = self.pose_net(inputs["0"], inputs[source])
                transforms[source] = pose_vec_to_matrix(axisangle, translation)
            if source != "s" and isinstance(self.oracle_pose, str):
                transforms[source] = with_true_part(
                    transforms[source], self._true_pose(batch, source), self.oracle_pose
                )
        return transforms

    def loss_transforms(
        self, batch: dict[str, Any], outputs: list[torch.Tensor]
    ) -> tuple[dict[str, torch.Tensor], dict[str, torch.Tensor]]:
        """The transforms the loss warps with: :meth:`source_transforms`, each temporal one corrected by the yaw
        search where ``yaw_search`` is on and then by ``pose_refinement`` Gauss-Newton steps where that is above 0
        (both fit to ``outputs``' finest-scale depth, detached, and act as constants on the gradient).

        Returns:
            ``({source: (B, 4, 4)}, stats)``: ``stats/yaw_search_offset_deg`` (mean |offset|) and
            ``stats/pose_refinement_deg`` / ``stats/pose_refinement_translation`` (mean size of the refinement's
            rotation and translation) for the corrections applied.
        """
        transforms = self.source_transforms(batch)
        temporal_sources = [s for s in transforms if s != "s"]
        stats: dict[str, torch.Tensor] = {}
        if not temporal_sources or not (self.yaw_search or self.pose_refinement):
            return transforms, stats
        target = batch["frames"]["0"]
        with torch.no_grad():
            size = tuple(target.shape[-2:])
            depth = self.method.predict(outputs[0].detach(), size, batch["inputs"]["0"])["depth"]
        offsets, corrections = [], []
        for source in temporal_sources:
            image = batch["frames"][source]
            if self.yaw_search:
                offset = search_yaw(image, target, depth, batch["K"], transforms[source].detach())
                transforms[source] = with_yaw_offset(transforms[source], offset)
                offsets.append(offset.abs())
            if self.pose_refinement:
                correction = refine_pose(
                    image, target, depth, batch["K"], transforms[source].detach(), iterations=self.pose_refinement
                )
                transforms[source] = with_pose_correction(transforms[source], correction)
                corrections.append(correction)
        if offsets:
            stats["stats/yaw_search_offset_deg"] = torch.rad2deg(torch.cat(offsets)).mean()
        if corrections:
            applied = torch.cat(corrections)
            stats["stats/pose_refinement_deg"] = torch.rad2deg(applied[:, :3].norm(dim=1)).mean()
            stats["stats/pose_refinement_translation"] = applied[:, 3:].norm(dim=1).mean()
        return transforms, stats

    def _true_pose(self, batch: dict[str, Any], source: str) -> torch.Tensor:
        if "poses_gt" not in batch:
            raise KeyError(
                f"system.oracle_pose={self.oracle_pose} needs ground-truth poses ('poses_gt'; synthetic data)"
            )
        return batch["poses_gt"][source]

    def compute_losses(self, batch: dict[str, Any]) -> dict[str, torch.Tensor]:
        """All loss terms of one batch (see the method's ``forward``)."""
        missing = [s for s in ["0", *self.source_ids] if s not in batch["frames"]]
        if missing:
            raise KeyError(
                f"batch lacks frames {missing} needed by sources {self.source_ids}; it has {sorted(batch['frames'])}"
            )
        outputs = self.depth_net(batch["inputs"]["0"])
        sources = {s: batch["frames"][s] for s in self.source_ids}
        transforms, pose_stats = self.loss_transforms(batch, outputs)
        temporal_sources = [s for s in transforms if s != "s"]
        losses = self.method(outputs, batch["frames"]["0"], sources, transforms, batch["K"])
        losses.update(pose_stats)
        temporal = [transforms[s] for s in temporal_sources]
        if temporal and "poses_gt" in batch and self.oracle_pose is not True:
            losses.update(pose_errors(transforms, batch["poses_gt"]))
        if temporal:
            # Monocular scale: the depth the loss asks for is proportional to this translation (metres per frame
            # in the data's units); a pose net stuck near zero motion pushes the depth out of its output range.
            with torch.no_grad():
                losses["stats/pose_translation"] = torch.stack([T[:, :3, 3].norm(dim=-1) for T in temporal]).mean()
        return losses

    def apply_schedules(self, step: int) -> None:
        """The two step schedules of training, both off at 0. Before ``released_rule_steps``, the mixture selects
        and gates by the released code's rule (posterior weights, ``gate=alpha``: one component trains everywhere, the
        other must earn pixels); from then on by the configured rule (the paper's by default). A from-scratch mixture
        in mode M learns under the first and not under the second (``docs/results/synthetic.md``, section 3's
        reproduction); the schedule lets the depth learn before the components compete. Before
        ``alpha_start_step``, ``L_alpha`` weighs 0 (section 33)."""
        if self.released_rule_steps:
            early = step < self.released_rule_steps
            self.method.selection, self.method.gate = ("posterior", "alpha") if early else self._configured_rule
        if self.alpha_start_step:  # and L_alpha from alpha_start_step on
            self.method.alpha_weight = 0.0 if step < self.alpha_start_step else self._configured_alpha_weight

    def on_train_batch_start(self, batch: Any, batch_idx: int) -> None:
        self.apply_schedules(self.global_step)
        trainable = self.global_step >= self.depth_frozen_steps
        if next(self.depth_net.parameters()).requires_grad == trainable:
            return  # nothing changes at this step: skip the loop over every depth parameter
        for parameter in self.depth_net.parameters():
            parameter.requires_grad_(trainable)

    def training_step(self, batch: dict[str, Any], batch_idx: int) -> torch.Tensor:
        losses = self.compute_losses(batch)
        bad = [key for key, value in losses.items() if not torch.isfinite(torch.as_tensor(value)).all()]
        if bad:
            values = {key: float(torch.as_tensor(losses[key]).detach()) for key in bad}
            raise FloatingPointError(f"non-finite loss at step {self.global_step} (batch {batch_idx}): {values}")
        batch_size = batch["frames"]["0"].shape[0]
        shown = {"stats/out_of_view"}  # the progress bar shows a run that cannot find its matches
        self.log_dict(
            {f"train/{k}": v for k, v in losses.items() if k != "loss" and k not in shown}, batch_size=batch_size
        )
        for key in shown & set(losses):
            self.log(f"train/{key}", losses[key], prog_bar=True, batch_size=batch_size)
        # The loss of the global batch (the mean over the ranks) in data-parallel training.
        self.log("train/loss", losses["loss"], prog_bar=True, batch_size=batch_size, sync_dist=True)
        return losses["loss"]

    # ---------------------------------------------------------------------------------------------- validation
    def evaluate_batch(self, batch: dict[str, Any]) -> tuple[dict[str, torch.Tensor], dict[str, torch.Tensor]]:
        """Per-image AbsRel, RMSE, Delta1 and the batch edge entropy against ``batch["depth_gt"]``, plus the
        predictions."""
        gt = batch["depth_gt"]
        pred = self.predict_depth(batch["inputs"]["0"], size=tuple(gt.shape[-2:]))
        depth, valid = protocol_depth(pred["depth"], gt, self.eval_min_depth, self.eval_max_depth, self.median_scaling)
        metrics = image_metrics_batch(depth, gt, valid)
        metrics = {key: metrics[key] for key in ("AbsRel", "RMSE", "Delta1")}
        metrics["EdgeEntropy"] = torch.tensor(edge_entropy(depth))
        if "mu" in pred:
            scaling = (self.eval_min_depth, self.eval_max_depth, self.median_scaling)
            metrics.update(mixture_stability(pred, gt, *scaling, dense_gt=self.dense_gt))
        return metrics, pred

    def validation_step(self, batch: dict[str, Any], batch_idx: int) -> None:
        if "depth_gt" not in batch:
            return
        metrics, pred = self.evaluate_batch(batch)
        batch_size = batch["depth_gt"].shape[0]
        for key, value in metrics.items():
            # sync_dist: the batch-size-weighted mean over every rank's images (each rank validates its share).
            self.log(
                f"val/{key}", value.float().mean(), batch_size=batch_size, prog_bar=key == "AbsRel", sync_dist=True
            )
        if batch_idx == 0:
            self.log_images(batch, pred)

    def log_images(self, batch: dict[str, Any], pred: dict[str, torch.Tensor]) -> None:
        """Input, depth, mixture weight and relative component difference (paper Fig. 3) to TensorBoard."""
        if not isinstance(self.logger, TensorBoardLogger):
            return
        writer = self.logger.experiment
        for i in range(min(self.num_logged_images, batch["inputs"]["0"].shape[0])):
            panels = {
                "input": to_uint8_image(batch["inputs"]["0"][i]),
                "depth": colorize_depth(pred["depth"][i]),
                "depth_gt": colorize_depth(batch["depth_gt"][i].clamp(min=self.eval_min_depth)),
            }
            if "alpha" in pred:
                panels["alpha"] = colorize_alpha(pred["alpha"][i])
                panels["component_difference"] = colorize_relative_difference(pred["mu"][i])
            for name, image in panels.items():
                writer.add_image(f"val_{i}/{name}", image, self.global_step, dataformats="HWC")

    # ----------------------------------------------------------------------------------------------- optimiser
    def configure_optimizers(self) -> Any:
        factory = self.optimizer_factory or (lambda params: torch.optim.Adam(params, lr=1e-4))
        if self.pose_net is None or self.pose_lr_scale == 1.0:
            optimizer = factory(self.parameters())
        else:
            pose = {id(p) for p in self.pose_net.parameters()}
            rest = [p for p in self.parameters() if id(p) not in pose]
            optimizer = factory([{"params": rest}, {"params": list(self.pose_net.parameters())}])
            optimizer.param_groups[1]["lr"] *= self.pose_lr_scale
        if self.scheduler_factory is None:
            return optimizer
        scheduler = self.scheduler_factory(optimizer)
        return {"optimizer": optimizer, "lr_scheduler": {"scheduler": scheduler, "interval": "epoch"}}

    def on_save_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        checkpoint["mixdepth"] = {
            "config": self.run_config,
            "provenance": self.run_provenance,
            "method": type(self.method).__name__,
            "out_channels": self.method.out_channels,
            "source_ids": self.source_ids,
        }
        # The training step draws from the global generator (e.g. the automasking noise); a resumed run continues
        # from the same state. Data order and augmentations have their own (mixdepth.data.sampling).
        checkpoint["mixdepth_rng"] = {"torch": torch.get_rng_state()}

    def on_load_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        state = checkpoint.get("mixdepth_rng")
        if state is not None:
            torch.set_rng_state(state["torch"])


ORACLE_POSE_CHOICES = (False, True, "rotation", "translation", "speed")


def _check_steps(name: str, value: Any) -> int:
    """``value`` if it is a non-negative integer (a count of steps; not a bool), else a ValueError naming ``name``."""
    if not isinstance(value, int) or isinstance(value, bool) or value < 0:
        raise ValueError(f"{name} must be a non-negative integer (steps), got {value!r}")
    return value
