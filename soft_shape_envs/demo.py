"""Demo episodes: each letter task (and a random one) driven by its own constant action.

The target's action is the constant action whose steady state is the target, so the
episode shows the arm creeping into the shape. Frames are written as GIFs with Pillow
(a matplotlib dependency: nothing beyond the base install).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from soft_shape_envs.tasks import LETTERS

DEMO_TARGETS = (*LETTERS, "random")
FRAME_EVERY_STEPS = 5
FRAME_DURATION_MS = 50


def write_gif(path: Path, frames: list[NDArray[np.uint8]], duration_ms: int) -> None:
    """RGB frames (height, width, 3) as a looping GIF."""
    from PIL import Image

    images = [Image.fromarray(frame) for frame in frames]
    path.parent.mkdir(parents=True, exist_ok=True)
    images[0].save(path, save_all=True, append_images=images[1:], duration=duration_ms, loop=0)


def demo_episodes(out_dir: Path, steps: int = 200, seed: int = 0) -> list[tuple[str, float, Path]]:
    """One episode per demo target, written as ``episode_<target>.gif``.

    Returns:
        ``(target, final tracking error [m], gif path)`` per target.
    """
    from soft_shape_envs.arm_shape_v0 import SoftArmShapeEnv

    results = []
    for target in DEMO_TARGETS:
        env = SoftArmShapeEnv(target=target, render_mode="rgb_array", damping_model="uniform")
        _, info = env.reset(seed=seed)
        assert env.target.action is not None  # letters and random targets know theirs
        action = env.target.action.astype(np.float32)
        frames = [env.render()]
        for step in range(steps):
            _, _, terminated, _, info = env.step(action)
            if step % FRAME_EVERY_STEPS == FRAME_EVERY_STEPS - 1:
                frames.append(env.render())
            if terminated:
                break
        env.close()
        path = Path(out_dir) / f"episode_{target}.gif"
        write_gif(path, [np.asarray(f, dtype=np.uint8) for f in frames], FRAME_DURATION_MS)
        results.append((target, float(info["tracking_error_m"]), path))
    return results
