"""Success detectors: geometric truth and a small CNN on the stereo wrist frames.

``success_detector="geometric"`` (default) uses :meth:`InsertionEnv.insertion_state`: the tip is
within ``success_depth_tol`` of the seat, laterally within ``success_lateral_tol`` and tilted by
less than ``success_tilt_tol``.

``success_detector="vision"`` plays the role the paper gives YOLO: a small CNN
(:class:`SuccessCNN`, ~28k parameters) classifies the newest stereo pair as inserted or not. It
is trained by ``scripts/insertion/train_success_cnn.py`` on rendered frames labelled by the
geometric truth; the weights ship in ``embodied_envs/insertion/weights/success_cnn.pt``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from torch import nn

WEIGHTS_DIR = Path(__file__).resolve().parent / "weights"
DEFAULT_WEIGHTS = WEIGHTS_DIR / "success_cnn.pt"
TASK_INDEX = {"rj45": 0, "sfp": 1}


class SuccessCNN(nn.Module):
    """Binary classifier on a stereo pair: (B, 2, H, W, 3) uint8 -> logits (B,).

    The two RGB frames are stacked as 6 channels; a one-hot task code is appended after
    global pooling so one network serves both tasks.
    """

    def __init__(self, width: int = 32, n_tasks: int = 2) -> None:
        super().__init__()
        self.n_tasks = n_tasks
        self.features = nn.Sequential(
            nn.Conv2d(6, 16, 5, stride=2), nn.ReLU(),
            nn.Conv2d(16, width, 3, stride=2), nn.ReLU(),
            nn.Conv2d(width, width, 3, stride=1), nn.ReLU(),
            nn.Conv2d(width, width, 3, stride=1), nn.ReLU(),
        )
        self.head = nn.Sequential(nn.Linear(2 * width + n_tasks, 32), nn.ReLU(), nn.Linear(32, 1))

    #: rows / columns of the 84x84 frames the network looks at: the wrist cameras move with the
    #: hand that holds the part, so its tip and the receptacle mouth project into this window
    #: (the rest is table)
    CROP = (slice(14, 78), slice(10, 74))

    @classmethod
    def preprocess(cls, frames: torch.Tensor) -> torch.Tensor:
        """(B, 2, 84, 84, 3) uint8 -> (B, 6, 64, 64) float in [-0.5, 0.5] (cropped)."""
        rows, cols = cls.CROP
        x = frames[:, :, rows, cols].permute(0, 1, 4, 2, 3).float() / 255.0 - 0.5
        return x.reshape(x.shape[0], 6, x.shape[3], x.shape[4])

    def forward(self, frames: torch.Tensor, task: torch.Tensor) -> torch.Tensor:
        """Logits of "inserted" for a batch of stereo pairs and task indices."""
        h = self.features(self.preprocess(frames))
        # mean and max pooling: the mouth/tip region is small
        h = torch.cat([h.mean(dim=(2, 3)), h.amax(dim=(2, 3))], dim=1)
        onehot = nn.functional.one_hot(task.long(), self.n_tasks).float()
        return self.head(torch.cat([h, onehot], dim=1)).squeeze(1)


class VisionSuccessDetector:
    """Wraps a trained :class:`SuccessCNN` for one task.

    Args:
        model: the network (eval mode is set here).
        task: ``"rj45"`` or ``"sfp"``.
        threshold: probability above which a frame counts as inserted.
    """

    def __init__(self, model: SuccessCNN, task: str, threshold: float = 0.5) -> None:
        if task not in TASK_INDEX:
            raise ValueError(f"task={task!r} is not valid; allowed values: {sorted(TASK_INDEX)}")
        self.model = model.eval()
        self.task = torch.tensor([TASK_INDEX[task]])
        self.threshold = float(threshold)

    @classmethod
    def load_default(cls, task: str, path: str | Path | None = None) -> VisionSuccessDetector:
        """Load the shipped weights (or ``path``); a clear error if they are missing."""
        path = Path(path) if path is not None else DEFAULT_WEIGHTS
        if not path.exists():
            raise FileNotFoundError(
                f"vision success detector weights not found at {path}; train them with "
                "python scripts/insertion/train_success_cnn.py")
        blob = torch.load(path, map_location="cpu", weights_only=True)
        model = SuccessCNN(width=int(blob["width"]))
        model.load_state_dict(blob["state_dict"])
        return cls(model, task, threshold=float(blob.get("threshold", 0.5)))

    @torch.no_grad()
    def probability(self, frame: np.ndarray) -> float:
        """P(inserted) for one stereo pair ``(2, H, W, 3)`` uint8."""
        x = torch.from_numpy(np.ascontiguousarray(frame))[None]
        return float(torch.sigmoid(self.model(x, self.task))[0])

    def predict(self, frame: np.ndarray) -> bool:
        """Inserted or not for one stereo pair."""
        return self.probability(frame) > self.threshold
