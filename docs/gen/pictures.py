"""The task pictures of the docs (``docs/img/``): ``softarm demo``'s GIFs at a small size,
and the tip task, which has no demo action, as its target's closed-form steady state.

    softarm demo --out /tmp/demo --steps 200
    python docs/gen/pictures.py /tmp/demo
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from PIL import Image

IMG = Path(__file__).resolve().parents[1] / "img"
SIZE_PX = 320
EVERY_FRAME = 2
COLOURS = 64
TIP_ACTION = (1.0, 1.0, 0.939, -1.0, -1.0, -1.0, -0.872, -0.097, 0.286, 0.79)
"""A constant action whose steady state puts the tip on the paper's target
(``results/tip_target_stability.md``, the 3-D least-bent fit)."""


def shrink_gif(source: Path, target: Path) -> None:
    """Every :data:`EVERY_FRAME`-th frame of ``source``, :data:`SIZE_PX` wide, as ``target``."""
    with Image.open(source) as gif:
        frames = []
        for index in range(0, gif.n_frames, EVERY_FRAME):
            gif.seek(index)
            small = gif.convert("RGB").resize((SIZE_PX, SIZE_PX), Image.BOX)
            frames.append(small.quantize(colors=COLOURS, method=Image.Quantize.FASTOCTREE))
        duration = gif.info.get("duration", 50) * EVERY_FRAME
    frames[0].save(
        target, save_all=True, append_images=frames[1:], duration=duration, loop=0, optimize=True
    )


def tip_picture(target: Path) -> None:
    """The tip task: the arm at the tip target's steady state, the target marked."""
    from soft_shape_envs.actuation import SplineTorqueMap
    from soft_shape_envs.config import RodConfig
    from soft_shape_envs.render import ArmRenderer
    from soft_shape_envs.settings import DEFAULT_MAX_TORQUE_DENSITY
    from soft_shape_envs.statics import equilibrium_from_element_torques
    from soft_shape_envs.targets import PAPER_TIP_TARGET_M

    config = RodConfig()
    torques = np.zeros((3, config.n_elements))
    torque_map = SplineTorqueMap(config.n_elements, config.length_m, DEFAULT_MAX_TORQUE_DENSITY)
    torque_map.element_torques(np.array(TIP_ACTION), torques)
    nodes, _ = equilibrium_from_element_torques(config, torques)
    frame = ArmRenderer(config.length_m).draw(
        nodes.T, nodes.T[config.tracking_nodes()], np.array([PAPER_TIP_TARGET_M]), 0.0
    )
    image = Image.fromarray(frame).resize((SIZE_PX, SIZE_PX), Image.LANCZOS)
    image.save(target, optimize=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("demo", type=Path, help="the folder softarm demo wrote")
    args = parser.parse_args()
    IMG.mkdir(exist_ok=True)
    for source in sorted(args.demo.glob("episode_*.gif")):
        shrink_gif(source, IMG / f"task_{source.stem.removeprefix('episode_')}.gif")
    tip_picture(IMG / "task_tip.png")


if __name__ == "__main__":
    main()
