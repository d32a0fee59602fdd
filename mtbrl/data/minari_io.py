"""Minari interop: export a task batch file as a Minari dataset and import one back.

Minari (https://minari.farama.org) is an optional extra (``pip install 'mtbrl[minari]'``); it is
imported inside the functions, so ``import mtbrl.data`` never needs it. Datasets are written in
Minari's "arrow" format (needs only pyarrow, readable by every Minari >= 0.5). mtbrl's metadata is
kept as a JSON string under the dataset metadata key ``mtbrl_metadata``; per-episode bookkeeping
(original episode id, first step, whether the episode was cut short) goes in each episode's
metadata, so an export followed by an import gives back the same arrays.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from mtbrl.data.io import read_task_batch, write_task_batch
from mtbrl.errors import DataError, TaskError

MTBRL_KEY = "mtbrl_metadata"
DATA_FORMAT = "arrow"
# Recomputed by write_task_batch on import, so not carried over from the exported file.
_DERIVED = ("format_version", "package_version", "n_transitions", "obs_dim", "act_dim",
            "content_sha256")


def _require_minari():
    """The minari module, or one DataError saying how to install it."""
    try:
        import minari  # noqa: F401
        from minari.data_collector.episode_buffer import EpisodeBuffer
        from minari.dataset.minari_dataset import MinariDataset, parse_dataset_id
        from minari.dataset.minari_storage import MinariStorage
    except ImportError:
        raise DataError("Minari export/import needs the minari package: "
                        "pip install 'mtbrl[minari]'") from None
    return minari, EpisodeBuffer, MinariDataset, MinariStorage, parse_dataset_id


def _datasets_root(data_path: str | Path | None) -> Path:
    """`data_path`, else $MINARI_DATASETS_PATH, else Minari's default ~/.minari/datasets."""
    if data_path is not None:
        return Path(data_path)
    env = os.environ.get("MINARI_DATASETS_PATH")
    return Path(env) if env else Path.home() / ".minari" / "datasets"


def _episode_slices(arrays: dict[str, np.ndarray], path: Path) -> list[slice]:
    """Row ranges of each episode (rows already sorted by episode, step); checks they chain."""
    episode, step = arrays["episode"], arrays["step"]
    starts = np.flatnonzero(np.diff(episode, prepend=episode[0] - 1) != 0)
    ends = np.append(starts[1:], len(episode))
    slices = [slice(int(a), int(b)) for a, b in zip(starts, ends)]
    for sl in slices:
        if np.any(np.diff(step[sl]) != 1):
            raise DataError(f"{path}: episode {episode[sl.start]} has non-consecutive or repeated "
                            f"'step' values; Minari needs each episode as one unbroken sequence")
        gaps = np.flatnonzero(np.any(arrays["next_obs"][sl][:-1] != arrays["obs"][sl][1:], axis=1))
        if len(gaps):
            raise DataError(f"{path}: episode {episode[sl.start]} step {step[sl][gaps[0]]}: next_obs "
                            f"differs from the following row's obs; Minari stores one observation "
                            f"sequence per episode")
    return slices


def export_minari(parquet_path: str | Path, dataset_id: str,
                  data_path: str | Path | None = None) -> str:
    """Write the task batch at `parquet_path` as Minari dataset `dataset_id` (e.g. "mtbrl/cheetah-v0").

    The dataset goes to `<data_path>/<dataset_id>/data` (`data_path` None: $MINARI_DATASETS_PATH,
    else ~/.minari/datasets), built in a hidden folder beside it and renamed into place. Returns
    the dataset's folder. An episode whose last step is neither terminal nor truncated (a batch
    cut mid-episode) is exported with truncation True there.
    """
    _, EpisodeBuffer, _, MinariStorage, parse_dataset_id = _require_minari()
    import gymnasium

    parquet_path = Path(parquet_path)
    arrays, meta = read_task_batch(parquet_path)
    if len(arrays["obs"]) == 0:
        raise DataError(f"{parquet_path}: task batch has no transitions; nothing to export")
    try:
        parse_dataset_id(dataset_id)
    except (ValueError, TypeError):
        raise DataError(f"Minari dataset id {dataset_id!r} is malformed; expected "
                        f"'(namespace/)name-v<N>', e.g. 'mtbrl/halfcheetah-vel-v0'") from None
    final = _datasets_root(data_path) / dataset_id
    if final.exists():
        raise DataError(f"Minari dataset {dataset_id!r} already exists at {final}; "
                        f"delete it or choose another id/version")

    order = np.lexsort((arrays["step"], arrays["episode"]))
    arrays = {name: values[order] for name, values in arrays.items()}
    slices = _episode_slices(arrays, parquet_path)
    obs_dim, act_dim = meta["obs_dim"], meta["act_dim"]
    env_spec, max_action = None, np.inf
    try:
        from mtbrl.envs import get_distribution

        spec = get_distribution(meta.get("distribution"))
        max_action = spec.max_action
        horizon = (meta.get("collector") or {}).get("horizon") or spec.horizon
        env_spec = gymnasium.envs.registration.EnvSpec(
            id=spec.env_id, entry_point=spec.entry_point, max_episode_steps=int(horizon),
            kwargs={"task": meta.get("task")})
    except TaskError:
        pass  # unknown distribution: no env to recover, unbounded actions
    obs_space = gymnasium.spaces.Box(-np.inf, np.inf, (obs_dim,), np.float32)
    act_space = gymnasium.spaces.Box(-max_action, max_action, (act_dim,), np.float32)

    buffers, episode_meta = [], []
    for i, sl in enumerate(slices):
        terminal, truncated = arrays["terminal"][sl].copy(), arrays["truncated"][sl].copy()
        open_end = not (terminal[-1] or truncated[-1])
        truncated[-1] |= open_end
        buffers.append(EpisodeBuffer(
            id=i, observations=np.concatenate([arrays["obs"][sl], arrays["next_obs"][sl][-1:]]),
            actions=arrays["action"][sl], rewards=arrays["reward"][sl],
            terminations=terminal, truncations=truncated))
        episode_meta.append({"mtbrl_episode": int(arrays["episode"][sl.start]),
                             "mtbrl_first_step": int(arrays["step"][sl.start]),
                             "mtbrl_open_end": bool(open_end)})

    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{final.name}.", suffix=".tmp", dir=final.parent))
    try:
        import minari

        storage = MinariStorage.new(tmp / "data", observation_space=obs_space,
                                    action_space=act_space, env_spec=env_spec,
                                    data_format=DATA_FORMAT, jpeg_encoding=False)
        storage.update_episodes(buffers)
        storage.update_episode_metadata(episode_meta, range(len(buffers)))
        algorithm = (meta.get("collector") or {}).get("algorithm")
        storage.update_metadata({
            "dataset_id": dataset_id, "minari_version": minari.__version__,
            "description": f"mtbrl {meta.get('distribution')} task batch "
                           f"(task {json.dumps(meta.get('task'))}) exported from {parquet_path.name}",
            **({"algorithm_name": str(algorithm)} if algorithm else {}),
            MTBRL_KEY: json.dumps(meta)})
        os.replace(tmp, final)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return str(final)


def _dataset_dir(dataset_id_or_path: str | Path, data_path: str | Path | None) -> Path:
    """The folder holding metadata.json: an id under the datasets root, else a path."""
    root = _datasets_root(data_path)
    given = Path(dataset_id_or_path)
    for candidate in (root / str(dataset_id_or_path) / "data", given / "data", given):
        if (candidate / "metadata.json").is_file():
            return candidate
    raise DataError(f"Minari dataset {str(dataset_id_or_path)!r} not found (looked under {root} "
                    f"and as a path); nothing is downloaded, export or copy it there first")


def import_minari(dataset_id_or_path: str | Path, out_parquet: str | Path, distribution: str,
                  task: Any = None, task_index: int = 0,
                  data_path: str | Path | None = None) -> dict:
    """Convert a local Minari dataset into a task batch file for `distribution`; returns its metadata.

    `dataset_id_or_path` is an id under `data_path` (None: $MINARI_DATASETS_PATH, else
    ~/.minari/datasets) or a dataset folder. Spaces must be 1-D Boxes of the distribution's
    obs_dim/act_dim. The task, split and the rest of the metadata come from the dataset's stored
    mtbrl metadata when present (else `task`, split "train"); `task_index` fills that column.
    """
    _, _, MinariDataset, _, _ = _require_minari()
    import gymnasium

    from mtbrl.envs import check_task, get_distribution

    spec = get_distribution(distribution)
    where = _dataset_dir(dataset_id_or_path, data_path)
    name = f"Minari dataset {str(dataset_id_or_path)!r}"
    try:
        dataset = MinariDataset(where)
    except (ValueError, ImportError, AssertionError, KeyError, OSError) as exc:
        raise DataError(f"{name}: cannot be read at {where} ({exc})") from None
    for kind, space, width in (("observation", dataset.observation_space, spec.obs_dim),
                               ("action", dataset.action_space, spec.act_dim)):
        if not isinstance(space, gymnasium.spaces.Box):
            raise DataError(f"{name}: {kind} space is {type(space).__name__}, expected a Box of "
                            f"width {width} for {distribution}")
        if space.shape != (width,):
            got = f"width {space.shape[0]}" if len(space.shape) == 1 else f"shape {space.shape}"
            raise DataError(f"{name}: {kind} {got}, expected width {width} for {distribution}")

    raw = dataset.storage.metadata.get(MTBRL_KEY)
    stored = json.loads(raw) if isinstance(raw, str) else {}
    if stored.get("distribution", distribution) != distribution:
        raise DataError(f"{name}: holds {stored['distribution']} data, expected {distribution}")
    indices = list(dataset.episode_indices)
    episode_meta = list(dataset.storage.get_episode_metadata(indices))

    columns: dict[str, list[np.ndarray]] = {k: [] for k in (
        "episode", "step", "obs", "action", "reward", "next_obs", "terminal", "truncated")}
    returns = []
    for position, (episode, emeta) in enumerate(zip(dataset.iterate_episodes(indices), episode_meta)):
        n = len(episode.rewards)
        if n == 0:
            continue
        obs, actions = np.asarray(episode.observations), np.asarray(episode.actions)
        if obs.shape != (n + 1, spec.obs_dim) or actions.shape != (n, spec.act_dim):
            raise DataError(f"{name}: episode {episode.id} has observations {obs.shape} and actions "
                            f"{actions.shape}, expected ({n + 1}, {spec.obs_dim}) and "
                            f"({n}, {spec.act_dim})")
        truncated = np.asarray(episode.truncations, dtype=bool).copy()
        terminal = np.asarray(episode.terminations, dtype=bool)
        if emeta.get("mtbrl_open_end"):
            truncated[-1] = False
        elif terminal[-1] or truncated[-1]:
            returns.append(float(np.sum(episode.rewards)))
        first = int(emeta.get("mtbrl_first_step", 0))
        columns["episode"].append(np.full(n, int(emeta.get("mtbrl_episode", position))))
        columns["step"].append(np.arange(first, first + n))
        columns["obs"].append(obs[:-1])
        columns["next_obs"].append(obs[1:])
        columns["action"].append(actions)
        columns["reward"].append(np.asarray(episode.rewards).reshape(n))
        columns["terminal"].append(terminal)
        columns["truncated"].append(truncated)
    if not columns["obs"]:
        raise DataError(f"{name}: has no transitions; nothing to import")
    arrays = {k: np.concatenate(v) for k, v in columns.items()}
    arrays["task_index"] = np.full(len(arrays["reward"]), task_index)

    chosen = stored.get("task") if stored.get("task") is not None else task
    meta = {k: v for k, v in stored.items() if k not in _DERIVED}
    meta.update({"distribution": distribution, "task_index": int(task_index),
                 "task": None if chosen is None else check_task(distribution, chosen),
                 "split": stored.get("split", "train"), "source": f"minari:{dataset.id}"})
    meta.setdefault("episode_returns", returns)
    return write_task_batch(out_parquet, arrays, meta)
