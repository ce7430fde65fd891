"""Drawing helpers for the lessons: animations of frames, the road map and trajectories.

Everything is plain matplotlib (no ffmpeg, no ``pymunk.matplotlib_util``, which pymunk 7
deprecates). Map plots are in metres, world frame: x right, y up.

>>> import gymnasium as gym, igrl_edu
>>> env = gym.make("igrl_edu/CarWorld-v0", render_mode="rgb_array")
>>> obs, info = env.reset(seed=0)
>>> frames = [env.render()]
>>> for _ in range(20):
...     _ = env.step(env.action_space.sample())
...     frames.append(env.render())
>>> html = animate(frames)  # display(html) in a notebook
"""
from __future__ import annotations

from typing import Sequence

import numpy as np


def animate(frames: Sequence[np.ndarray], fps: int = 10, scale: float = 2.0):
    """An HTML/JavaScript player of ``frames`` for a notebook.

    Args:
        frames: images of one shape: (H, W, 3) uint8 (``render()`` frames) or float in [0, 1];
            (3, H, W) arrays (image observations) are moved to channels-last.
        fps: frames per second of the player.
        scale: inches of figure per 100 pixels of frame.

    Returns:
        ``IPython.display.HTML`` made by matplotlib's ``FuncAnimation.to_jshtml()``.
    """
    import matplotlib.pyplot as plt
    from IPython.display import HTML
    from matplotlib.animation import FuncAnimation

    if len(frames) == 0:
        raise ValueError("animate() needs at least one frame")
    images = [_channels_last(f) for f in frames]
    h, w = images[0].shape[:2]
    fig, ax = plt.subplots(figsize=(w / 100 * scale, h / 100 * scale))
    ax.set_axis_off()
    fig.subplots_adjust(0, 0, 1, 1)
    shown = ax.imshow(images[0], interpolation="nearest")

    def update(i):
        shown.set_data(images[i])
        return (shown,)

    anim = FuncAnimation(fig, update, frames=len(images), interval=1000.0 / fps, blit=True)
    html = anim.to_jshtml(fps=fps)
    plt.close(fig)
    return HTML(html)


def _channels_last(frame) -> np.ndarray:
    a = np.asarray(frame)
    if a.ndim == 3 and a.shape[0] == 3 and a.shape[-1] != 3:
        a = np.moveaxis(a, 0, -1)
    if a.ndim != 3 or a.shape[-1] != 3:
        raise ValueError(f"frames must be (H, W, 3) or (3, H, W) images; got shape {a.shape}")
    return a


def plot_road(ax, road=None, **imshow_kw):
    """Draw the road's raster on ``ax`` in world metres (x right, y up).

    Args:
        ax: a matplotlib Axes.
        road: an :class:`igrl_edu.envs.road.Road` (the default map if None).
        **imshow_kw: passed to ``ax.imshow``.

    Returns:
        the ``AxesImage``.
    """
    if road is None:
        from igrl_edu.envs.road import default_road

        road = default_road()
    kw = {"interpolation": "nearest", "origin": "upper"}
    kw.update(imshow_kw)
    image = ax.imshow(road.raster, extent=road.raster_extent, **kw)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    return image


def plot_trajectory(ax, xy, **plot_kw):
    """Draw a path of positions ``xy`` (shape (T, 2), metres) on ``ax``; marks the start.

    Returns:
        the ``Line2D`` of the path.
    """
    xy = np.asarray(xy, dtype=float)
    if xy.ndim != 2 or xy.shape[1] != 2:
        raise ValueError(f"xy must have shape (T, 2); got {xy.shape}")
    (line,) = ax.plot(xy[:, 0], xy[:, 1], **plot_kw)
    if len(xy):
        ax.plot(xy[0, 0], xy[0, 1], "o", color=line.get_color(), ms=4)
    return line
