"""Training of the calibration network on synthetic road scenes, on the CPU.

Images come from :mod:`roadsync.calib.render` with known pitch, roll and vfov; the loss is
the paper's (:func:`roadsync.calib.losses.calib_loss`). A pool of rendered scenes is kept in
memory and a fraction of it is re-rendered after every pass, so the network sees fresh
scenes without paying the rendering cost at every step. Horizontal flips (roll -> -roll)
double the pool for free.
"""

from __future__ import annotations

import json
import logging
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from roadsync.calib.render import SceneParams, render_scene, sample_params

__all__ = ["TrainConfig", "make_batch", "train"]

log = logging.getLogger(__name__)

ASPECTS = (4 / 3, 3 / 2, 16 / 10, 16 / 9)


@dataclass
class TrainConfig:
    """Settings of one training run (defaults: the shipped small model)."""

    backbone: str = "resnet18"
    short_side: int = 112  # input images are resized so the short side has this many pixels
    max_long_side: int = 200
    batch_size: int = 16
    minutes: float = 40.0  # wall-clock budget of the training loop
    pool_size: int = 2000  # rendered scenes kept in memory
    refresh_fraction: float = 0.25  # share of the pool re-rendered per pass
    lr: float = 1e-3
    weight_decay: float = 1e-4
    threads: int = 1
    seed: int = 0
    out: str = "calib_model.pt"
    init: str = ""  # model file to start from (fine-tuning); "" = random weights
    loss_weights: tuple[float, float, float] = (1.0, 1.0, 1.0)  # pitch, roll, vfov; paper = 1s


def _size(aspect: float, cfg: TrainConfig) -> tuple[int, int]:
    w = min(round(cfg.short_side * aspect), cfg.max_long_side)
    return w, cfg.short_side


def make_batch(params: list[SceneParams], width: int, height: int) -> tuple[Any, dict[str, Any]]:
    """Rendered, normalised images (B, 3, H, W) and their truth (radians) as torch tensors."""
    import torch

    from roadsync.calib.infer import normalise

    imgs = np.stack([render_scene(p, width, height) for p in params])
    truth = {
        "pitch": torch.tensor([math.radians(p.pitch_deg) for p in params], dtype=torch.float32),
        "roll": torch.tensor([math.radians(p.roll_deg) for p in params], dtype=torch.float32),
        "vfov": torch.tensor([math.radians(p.vfov_deg) for p in params], dtype=torch.float32),
    }
    return normalise(imgs), truth


class _Pool:
    """Rendered scenes grouped by aspect ratio, partly re-rendered on demand."""

    def __init__(self, cfg: TrainConfig, rng: np.random.Generator) -> None:
        self.cfg, self.rng = cfg, rng
        n = cfg.pool_size // len(ASPECTS)
        self.groups = [self._render(a, n) for a in ASPECTS]

    def _render(self, aspect: float, n: int) -> tuple[np.ndarray, np.ndarray]:
        w, h = _size(aspect, self.cfg)
        params = [sample_params(self.rng) for _ in range(n)]
        imgs = np.stack([render_scene(p, w, h) for p in params])
        truth = np.array([[p.pitch_deg, p.roll_deg, p.vfov_deg] for p in params])
        return imgs, np.radians(truth)

    def refresh(self) -> None:
        for i, a in enumerate(ASPECTS):
            imgs, truth = self.groups[i]
            k = int(len(imgs) * self.cfg.refresh_fraction)
            idx = self.rng.choice(len(imgs), k, replace=False)
            new_imgs, new_truth = self._render(a, k)
            imgs[idx], truth[idx] = new_imgs, new_truth

    def batches(self) -> Any:
        order = [
            g
            for g, (imgs, _) in enumerate(self.groups)
            for _ in range(len(imgs) // self.cfg.batch_size)
        ]
        for j in self.rng.permutation(len(order)):
            g = order[j]
            imgs, truth = self.groups[g]
            perm = self.rng.permutation(len(imgs))[: self.cfg.batch_size]
            yield imgs[perm], truth[perm].copy()


def train(cfg: TrainConfig) -> dict[str, Any]:
    """Train a CalibNet for ``cfg.minutes`` and save it (weights fp16 + metadata) to cfg.out."""
    import torch

    from roadsync.calib.infer import normalise, save_model
    from roadsync.calib.losses import calib_loss
    from roadsync.calib.model import CalibNet

    torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    t0 = time.time()
    pool = _Pool(cfg, rng)
    log.info("rendered a pool of %d scenes in %.0f s", cfg.pool_size, time.time() - t0)
    if cfg.init:
        from roadsync.calib.infer import load_model

        model = load_model(cfg.init).net
    else:
        model = CalibNet(cfg.backbone)
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    budget_s, start = cfg.minutes * 60.0, time.time()
    step, history = 0, []
    model.train()
    while time.time() - start < budget_s:
        for imgs, truth in pool.batches():
            frac = min((time.time() - start) / budget_s, 1.0)
            for group in opt.param_groups:  # warm-up then cosine decay, by wall time
                warm = min(1.0, 20 * frac + 0.05)
                group["lr"] = cfg.lr * warm * 0.5 * (1 + math.cos(math.pi * frac))
            flip = rng.random(len(imgs)) < 0.5
            imgs = np.where(flip[:, None, None, None], imgs[:, :, ::-1], imgs)
            truth[flip, 1] *= -1.0
            t = torch.tensor(truth, dtype=torch.float32)
            pred = model.angles(normalise(imgs))
            loss = calib_loss(
                pred, {"pitch": t[:, 0], "roll": t[:, 1], "vfov": t[:, 2]}, cfg.loss_weights
            )
            opt.zero_grad()
            loss.backward()
            opt.step()
            step += 1
            if step % 20 == 0:
                err = (torch.stack([pred["pitch"], pred["roll"], pred["vfov"]], 1) - t).abs()
                med = np.degrees(err.median(0).values.detach().numpy())
                history.append(
                    {
                        "step": step,
                        "s": round(time.time() - start),
                        "loss": loss.item(),
                        "median_err_deg": [round(float(x), 2) for x in med],
                    }
                )
                log.info(
                    "step %d %.0fs loss %.4f median err pitch/roll/vfov %s deg",
                    step,
                    time.time() - start,
                    loss.item(),
                    np.round(med, 2),
                )
            if time.time() - start >= budget_s:
                break
        pool.refresh()
    meta = {
        **asdict(cfg),
        "steps": step,
        "train_s": round(time.time() - start),
        "history": history[-50:],
    }
    save_model(
        model, cfg.out, short_side=cfg.short_side, max_long_side=cfg.max_long_side, meta=meta
    )
    (Path(cfg.out).with_suffix(".log.json")).write_text(json.dumps(meta, indent=1))
    return meta
