"""The in-memory source: expert rollouts straight into an ``Episodes`` store on the accelerator.

    src = memory.from_rollouts("spatial", episodes_per_task=20, resolution=128)
    loader = Loader(src, LoaderConfig.for_model(cfg, 64), tok)

No disk and no TensorFlow: the experts run batched (``envs.demos.collect_demos``), the frames stay
on the default device as uint8 arrays, and the loader applies the same transforms (in JAX) and
builds the same ``Batch`` as it does for RLDS datasets on disk. The one difference from a written
dataset is JPEG: the RLDS writer stores JPEG-compressed frames, this source keeps them exact.
"""

from __future__ import annotations

import jax
import numpy as np

from train.data.episodes import ArrayImages, Episodes


def from_demos(demos, name: str | None = None, device: bool = True) -> Episodes:
    """An ``Episodes`` store of ``envs.demos.Demos``, with their privileged state; frames moved to
    the default device unless ``device=False``. Demos collected with ``render=False`` give a
    state-only store (for state policies)."""
    if demos.frames is None and demos.privileged is None:
        raise ValueError("demos: these were collected with render=False and hold no frames; a training "
                         "source needs them (collect with render=True)")
    put = jax.device_put if device else (lambda x: x)
    images = {} if demos.frames is None else {
        "image": ArrayImages(put(np.ascontiguousarray(demos.frames[:, 0]))),
        "wrist_image": ArrayImages(put(np.ascontiguousarray(demos.frames[:, 1])))}
    return Episodes(name=name or f"cogvla_{demos.suite}", lengths=demos.lengths, action=demos.action,
                    state=demos.state, joint_state=demos.joint_state, instruction=list(demos.instruction),
                    file_path=[demos.file_path(e) for e in range(demos.num_episodes)], images=images,
                    where=f"<memory: {demos.suite} expert rollouts>", privileged=demos.privileged,
                    kick_count=demos.kick_count)


def from_rollouts(suite: str, episodes_per_task: int, resolution: int = 128, tasks=None, seed: int = 0,
                  physics: str = "auto", batch_size: int | None = None, name: str | None = None,
                  progress: bool | None = None, split: str = "train", render: bool = True,
                  noise: float = 0.0, noise_every: int = 1) -> Episodes:
    """Roll the experts out on ``episodes_per_task`` initial states of each task (of the training
    split unless told otherwise: never the states ``cogvla eval`` scores) and keep the result
    (``render=False``: no frames, the privileged state only, for state policies; ``noise``: the
    experts' executed arm actions perturbed, DART-style, on every ``noise_every``-th step,
    ``envs.demos.collect_demos``)."""
    from envs.demos import collect_demos, init_ids_for
    from envs.env import episode_grid, make_env

    env = make_env(suite, physics=physics, resolution=resolution)
    tid, iid = episode_grid(range(len(env.tasks)) if tasks is None else list(tasks),
                            init_ids_for(episodes_per_task, seed, split=split))
    return from_demos(collect_demos(env, tid, iid, split=split, batch_size=batch_size, progress=progress,
                                    render=render, noise=noise, noise_every=noise_every), name=name)


def from_arrays(name: str, lengths, action, state, joint_state, instruction, file_path, image, wrist_image,
                privileged=None) -> Episodes:
    """An ``Episodes`` store from numpy (or jax) arrays: flat (N, ...) steps split by ``lengths``
    (``privileged``: an (N, P) privileged state column, for state policies)."""
    return Episodes(name=name, lengths=lengths, action=np.asarray(action, np.float32),
                    state=np.asarray(state, np.float32), joint_state=np.asarray(joint_state, np.float32),
                    instruction=list(instruction), file_path=list(file_path),
                    images={"image": ArrayImages(image), "wrist_image": ArrayImages(wrist_image)},
                    privileged=privileged)
