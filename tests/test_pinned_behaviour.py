"""Pinned behaviour: an expert episode, a collected episode and a training step.

Refactoring the world, the expert or the collector must not change what they record. This test
compares, with the reference recorded in ``tests/data/pinned/``,

- one whole expert episode (no cameras) on a seed outside ``TUNING_SEEDS``: every recorded array,
  the stage timeline, the scene and the statistics;
- one collection of two short episodes through ``doorpass collect``'s rollout path (Ray tasks, the
  per-worker rollout, packing, the zarr store on disk) with 24x32 images, read back from the store;
- one optimizer step of the ``state`` diffusion policy on a fixed batch: the loss, every
  parameter's gradient and update.

Bit-for-bit digests do not carry from one CPU to another: the expert's episode, identical to the
last bit for 183 steps, drifts apart after a contact once OpenBLAS takes another kernel
(``OPENBLAS_CORETYPE=Sandybridge`` on an AVX2 machine: state mean |difference| 2e-5 rad, 99th
percentile 3e-4, one entry 0.02; the same stage timeline), and AdamW's update rounds differently
with AVX-512. So what must match exactly is what a refactor cannot change by rounding (the scene,
the stage sequence, success, the number of steps, timestamps) and the rest is compared within
bounds 10-50 times that drift, which a changed behaviour exceeds: the expert's creep speed
0.21 m/s instead of 0.22 gives a state mean |difference| of 5e-3, its grasp 5 mm deeper another
episode length (and a test below checks the comparison itself). The reference was recorded from commit 9379eba, whose
SHA-256 digests equalled those of commit 8ad05e7 (the code before the world was split) on the
machine where both ran; schema version 2's unified statistics (``joint_limit_steps`` gone,
``collision_events`` counted over substeps, ``progress["max_door_angle"]`` gone) and its six
hand-to-handle columns are recorded as 9379eba wrote them. The expert episode was recorded again
when the model came to be built with MuJoCo's ``MjSpec`` instead of MJCF text: its numbers no
longer pass through the text's six significant digits (largest changes 8e-6 kg·m² in an inertia,
2e-6 in a body orientation), and the episode came out one step longer (417), with the same stages
and the rest within the bounds below; the collected episodes and the training step did not change.
It was recorded again when the drive through came to follow a smooth curve onto the doorway's line
instead of a polyline with corners (the same 417 steps and stages, ``clear`` one step sooner, the
largest contact force 334 N instead of 423 N); the two collected episodes then took the MjSpec
model's last-digit changes too (their lateral slip moved by 3e-9 m/s), the training step did not.
It was recorded again when the gripper's servo came to squeeze with twice the force (160 N limit,
so 80 N on each pad, the stiffness doubled) and MuJoCo's no-slip solver came to run after each
step: the same stages, each of the last three one or two steps sooner, 415 steps instead of 417,
the largest contact force 498 N instead of 334 N (the leaf landing on the robot in the drive
through); the two collected episodes' lateral slip moved by 1e-9 m/s, the training step did not.
It was recorded again when the drive through's brace came to hold the leaf at a fixed angle and the
IK to let the folding right arm pass the bracing left one: the same 415 steps and stages, the
largest contact force 389 N instead of 498 N; the collected episodes and the training step did
not change. It was recorded again when the right hand came to step off the leaf before it folds,
the brace to push the leaf wider before the base sets off and the drive's curve to be longer: the
same stages, ``drive_through`` 6 steps and ``clear`` 18 steps later, 433 steps instead of 415, the
largest contact force 353 N instead of 389 N; the collected episodes and the training step did not
change. It was recorded again when the approach came to hold both folded arms in joint space
(their task-space targets had stayed where the base left them, dragging the arms toward their
joint limits), the left arm to stay folded while the pull begins and unfold toward the lever
during its second part (it went out to a guard pose, then folded and unfolded again in the
hand-over), and a pull stalled near its end to go on to the hand-over: the same stages,
``reach`` to ``handover`` 2 steps later, ``push_open`` and every later stage 32-36 steps sooner,
401 steps instead of 433, the largest contact force 371 N instead of 353 N; the two collected
episodes (2 s of the approach) then count no joint-limit events (17 and 18 before) and a hundredth
of the sideways slip; the training step did not change.

Record the reference again, when a change of behaviour is intended, with
``python tests/test_pinned_behaviour.py --record`` (and say in the commit what changed).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

# At import, before any renderer exists: torch loading triton after an EGL context crashes Mesa.
from doorpass.policy import make_policy
from doorpass.seeding import TUNING_SEEDS

REFERENCE = Path(__file__).parent / "data" / "pinned"
EXPERT_SEED = (13, 0)
"""(collection seed, index) of the expert episode: 401 steps through every stage, a success."""
COLLECTION_SEED = 17
SHORT_RENDERED = ["episode.time_limit=2.0", "images.height=24", "images.width=32"]

EXACT_ARRAYS = ("timestamp",)
FLOAT_ARRAYS = ("state", "action", "privileged")
MEAN_BOUND = 1e-3
"""Largest mean |difference| of a float array (its units: rad, m, normalized gripper, N·m ...)."""
P99_BOUND = 2e-2
"""Largest 99th percentile of |difference| of a float array."""
STAGE_SHIFT_BOUND = 3
"""Control steps a stage may start earlier or later."""
STAT_RELATIVE_BOUND = 0.05
COUNT_BOUND = 5
"""Statistics: numbers within 5 % (counts within 5 % plus 5); everything else exact."""
IMAGE_MEAN_BOUND = 1.0
IMAGE_OUTLIER_FRACTION = 0.01
"""Frames: mean |difference| at most 1 level of 255, at most 1 % of pixels more than 16 apart."""
TRAIN_RELATIVE_BOUND = 1e-4
"""Training step: loss and gradients within 1e-4 relative (a gradient's sum: of its norm)."""
UPDATE_RELATIVE_BOUND = 1e-3
"""Training step: each parameter's update norm within 1e-3 relative. AdamW's first update is about
lr * sign(gradient), so entries whose gradient is near zero round to other values on other CPUs."""


def _episode_record(episode) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """(arrays, JSON record) of a recorded episode."""
    arrays = {f"images/{camera}": frames for camera, frames in sorted(episode.images.items())}
    arrays.update(
        state=episode.state, action=episode.action, privileged=episode.privileged, timestamp=episode.timestamp
    )
    record = {"meta": episode.meta.to_json(), "stage_names": list(episode.stage_names)}
    return arrays, json.loads(json.dumps(record))  # as the reference file holds it


def _close(ours: Any, reference: Any, where: str, problems: list[str]) -> None:
    """Statistics: bools, strings and None exact, numbers within the bounds, containers element-wise."""
    if isinstance(reference, dict):
        if set(ours) != set(reference):
            problems.append(f"{where}: keys {sorted(ours)} != {sorted(reference)}")
            return
        for key in reference:
            _close(ours[key], reference[key], f"{where}.{key}", problems)
    elif isinstance(reference, list):
        if len(ours) != len(reference):
            problems.append(f"{where}: {len(ours)} entries != {len(reference)}")
            return
        for i, (a, b) in enumerate(zip(ours, reference)):
            _close(a, b, f"{where}[{i}]", problems)
    elif isinstance(reference, bool) or reference is None or isinstance(reference, str):
        if ours != reference:
            problems.append(f"{where}: {ours!r} != {reference!r}")
    else:
        slack = STAT_RELATIVE_BOUND * abs(reference) + (COUNT_BOUND if isinstance(reference, int) else 1e-9)
        if abs(ours - reference) > slack:
            problems.append(f"{where}: {ours} differs from {reference} by more than {slack:.3g}")


def compare_episode(
    arrays: dict[str, np.ndarray], record: dict[str, Any], reference_arrays: dict[str, np.ndarray],
    reference_record: dict[str, Any], name: str,
) -> list[str]:
    """What differs between an episode and its reference beyond the bounds above, one line each."""
    problems: list[str] = []
    if set(arrays) != set(reference_arrays):
        return [f"{name}: arrays {sorted(arrays)} != {sorted(reference_arrays)}"]
    for key, reference in reference_arrays.items():
        ours = arrays[key]
        if ours.shape != reference.shape or ours.dtype != reference.dtype:
            problems.append(f"{name} {key}: {ours.dtype}{ours.shape} != {reference.dtype}{reference.shape}")
        elif key in EXACT_ARRAYS:
            if not np.array_equal(ours, reference):
                problems.append(f"{name} {key}: not equal")
        elif ours.size == 0:
            continue
        elif key in FLOAT_ARRAYS:
            difference = np.abs(ours.astype(np.float64) - reference)
            mean, p99 = difference.mean(), np.quantile(difference, 0.99)
            if mean > MEAN_BOUND or p99 > P99_BOUND:
                problems.append(f"{name} {key}: mean |difference| {mean:.2e}, 99th percentile {p99:.2e}")
        else:  # frames
            difference = np.abs(ours.astype(np.int16) - reference.astype(np.int16))
            mean, outliers = difference.mean(), (difference > 16).mean()
            if mean > IMAGE_MEAN_BOUND or outliers > IMAGE_OUTLIER_FRACTION:
                problems.append(f"{name} {key}: mean |difference| {mean:.2f}, {outliers:.1%} of pixels off by > 16")
    meta, reference_meta = dict(record["meta"]), dict(reference_record["meta"])
    stats, reference_stats = meta.pop("stats"), reference_meta.pop("stats")
    timeline, reference_timeline = meta.pop("stage_timeline"), reference_meta.pop("stage_timeline")
    if meta != reference_meta or record["stage_names"] != reference_record["stage_names"]:
        problems.append(f"{name}: meta or stage names differ: {meta} != {reference_meta}")
    if [stage for stage, _ in timeline] != [stage for stage, _ in reference_timeline]:
        problems.append(f"{name}: stages {timeline} != {reference_timeline}")
    elif any(abs(a - b) > STAGE_SHIFT_BOUND for (_, a), (_, b) in zip(timeline, reference_timeline)):
        problems.append(f"{name}: stage starts {timeline} != {reference_timeline}")
    if stats.get("steps") != reference_stats.get("steps"):
        problems.append(f"{name}: {stats.get('steps')} steps != {reference_stats.get('steps')}")
    _close(stats, reference_stats, f"{name} stats", problems)
    return problems


def _save(name: str, arrays: dict[str, np.ndarray], record: dict[str, Any]) -> None:
    REFERENCE.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(REFERENCE / f"{name}.npz", **arrays)
    (REFERENCE / f"{name}.json").write_text(json.dumps(record, indent=1, sort_keys=True) + "\n")


def _load(name: str) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    with np.load(REFERENCE / f"{name}.npz", allow_pickle=False) as arrays:
        return dict(arrays), json.loads((REFERENCE / f"{name}.json").read_text())


def expert_episode() -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    from doorpass.expert.rollout import EpisodeRunner
    from doorpass.sim.config import load_sim_config

    runner = EpisodeRunner(load_sim_config("paper"))
    try:
        episode = runner.run("paper", "nominal", *EXPERT_SEED, render=False)
    finally:
        runner.close()
    assert episode.meta.success  # the whole task, not a stub
    return _episode_record(episode)


def collected_episodes(store_path: Path) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Two episodes collected on the joined Ray by one worker (the second reuses its world), as one
    record: arrays ``<index>/<name>``, the JSON record ``{"<index>": record}``."""
    from doorpass.data import EpisodeStore, StoreShapes
    from doorpass.expert.rollout import run_episode
    from doorpass.services.collector.collect import CollectionRequest, collect
    from doorpass.sim.config import load_sim_config

    config = load_sim_config("paper", SHORT_RENDERED)
    request = CollectionRequest(
        store=store_path,
        episodes=2,
        workers=1,
        seed=COLLECTION_SEED,
        preset="paper",
        scenario="nominal",
        sim_config=config,
        shapes=StoreShapes.for_images(config.images.height, config.images.width),
    )
    summary = collect(request, run_episode)
    assert summary["written"] == 2
    store = EpisodeStore.open(store_path)
    episodes = [store.read_episode(key) for key in store.keys("success") + store.keys("failed")]
    arrays: dict[str, np.ndarray] = {}
    records: dict[str, Any] = {}
    for episode in sorted(episodes, key=lambda e: e.meta.index):
        episode_arrays, record = _episode_record(episode)
        arrays.update({f"{episode.meta.index}/{key}": value for key, value in episode_arrays.items()})
        records[str(episode.meta.index)] = record
    return arrays, records


def compare_collected(arrays, records, reference_arrays, reference_records) -> list[str]:
    if set(records) != set(reference_records):
        return [f"collected episodes {sorted(records)} != {sorted(reference_records)}"]

    def part(source: dict[str, np.ndarray], index: str) -> dict[str, np.ndarray]:
        return {key.split("/", 1)[1]: value for key, value in source.items() if key.split("/", 1)[0] == index}

    problems = []
    for index, reference in reference_records.items():
        problems += compare_episode(
            part(arrays, index), records[index], part(reference_arrays, index), reference, f"episode {index}"
        )
    return problems


def train_step() -> dict[str, Any]:
    """One AdamW step of a tiny ``state`` policy on a fixed batch: ``{"loss": float, "tensors":
    {name: {"grad_norm", "grad_sum", "update_norm"}}}`` (over the tensor's entries)."""
    import torch

    from doorpass.services.trainer.config import OptimizerConfig
    from doorpass.services.trainer.optim import build_optimizer
    from policy_inputs import random_batch, random_stats, tiny

    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # sums in another order would round differently
    try:
        config = tiny("state")
        torch.manual_seed(0)
        policy = make_policy(config, random_stats(config))
        before = {name: tensor.detach().clone() for name, tensor in policy.named_parameters()}
        settings = OptimizerConfig()
        optimizer = build_optimizer(policy.parameters(), settings.lr, settings.betas, settings.weight_decay)
        policy.train()
        loss = policy.compute_loss(random_batch(config, batch_size=4))
        loss.backward()
        optimizer.step()
        tensors = {}
        for name, tensor in policy.named_parameters():
            update = (tensor.detach() - before[name]).double()
            gradient = tensor.grad.double()
            tensors[name] = {
                "grad_norm": float(gradient.norm()),
                "grad_sum": float(gradient.sum()),
                "update_norm": float(update.norm()),
            }
        return {"loss": float(loss.detach()), "tensors": tensors}
    finally:
        torch.set_num_threads(threads)


def compare_train_step(ours: dict[str, Any], reference: dict[str, Any]) -> list[str]:
    """Loss, gradients and updates within the bounds above, one line for each that is not."""
    problems = []
    if abs(ours["loss"] - reference["loss"]) > TRAIN_RELATIVE_BOUND * abs(reference["loss"]):
        problems.append(f"loss {ours['loss']!r} != {reference['loss']!r}")
    if set(ours["tensors"]) != set(reference["tensors"]):
        return problems + [f"parameters {sorted(ours['tensors'])} != {sorted(reference['tensors'])}"]
    for name, expected in reference["tensors"].items():
        got = ours["tensors"][name]
        slack = {
            "grad_norm": TRAIN_RELATIVE_BOUND * expected["grad_norm"],
            "grad_sum": TRAIN_RELATIVE_BOUND * expected["grad_norm"],
            "update_norm": UPDATE_RELATIVE_BOUND * expected["update_norm"],
        }
        for key, value in expected.items():
            if abs(got[key] - value) > slack[key] + 1e-12:
                problems.append(f"{name} {key}: {got[key]!r} != {value!r}")
    return problems


def test_expert_episode_is_unchanged():
    assert EXPERT_SEED[0] not in TUNING_SEEDS
    assert compare_episode(*expert_episode(), *_load("expert"), "expert episode") == []


def test_collected_episodes_are_unchanged(tmp_path, ray_session):
    assert COLLECTION_SEED not in TUNING_SEEDS
    assert compare_collected(*collected_episodes(tmp_path / "demos.zarr"), *_load("collected")) == []


def test_one_training_step_is_unchanged():
    reference = json.loads((REFERENCE / "train_step.json").read_text())
    assert compare_train_step(train_step(), reference) == []


def test_the_bounds_catch_a_changed_episode():
    """The comparison itself: the reference passes; every joint target 0.01 rad off over the second
    half of the episode, a stage starting 5 steps late, another success or another scene each fail."""
    arrays, record = _load("expert")
    assert compare_episode(arrays, record, arrays, record, "same") == []

    offset = {**arrays, "action": arrays["action"].copy()}
    offset["action"][len(offset["action"]) // 2 :] += 0.01
    assert any("action" in line for line in compare_episode(offset, record, arrays, record, "offset"))

    late = json.loads(json.dumps(record))
    late["meta"]["stage_timeline"][5][1] += STAGE_SHIFT_BOUND + 2
    assert any("stage starts" in line for line in compare_episode(arrays, late, arrays, record, "late"))

    failed = json.loads(json.dumps(record))
    failed["meta"]["success"] = False
    assert compare_episode(arrays, failed, arrays, record, "failed") != []

    scene = json.loads(json.dumps(record))
    scene["meta"]["scene"]["door_mass"] += 1e-9
    assert compare_episode(arrays, scene, arrays, record, "scene") != []


def _same(a: tuple[dict[str, np.ndarray], dict[str, Any]], b: tuple[dict[str, np.ndarray], dict[str, Any]]) -> bool:
    """Two episodes recorded alike to the last bit (on one machine nothing may differ)."""
    return a[1] == b[1] and a[0].keys() == b[0].keys() and all(np.array_equal(a[0][k], b[0][k]) for k in a[0])


def test_a_worker_reusing_its_world_records_what_a_fresh_one_does():
    """The collector's workers keep their world (model, renderer) between episodes: the episodes
    must not depend on what the worker ran before."""
    from doorpass.expert.rollout import EpisodeRunner, run_episode, worker_runner
    from doorpass.sim.config import load_sim_config

    config = load_sim_config("paper", SHORT_RENDERED)
    reused = [_episode_record(run_episode(config, "paper", "nominal", COLLECTION_SEED, index)) for index in (1, 0)]
    assert worker_runner(load_sim_config("paper", SHORT_RENDERED)) is worker_runner(config)  # one per config
    fresh = []
    for index in (1, 0):
        runner = EpisodeRunner(config)
        try:
            fresh.append(_episode_record(runner.run("paper", "nominal", COLLECTION_SEED, index)))
        finally:
            runner.close()
    assert all(_same(a, b) for a, b in zip(reused, fresh))


if __name__ == "__main__":
    import os
    import tempfile

    import ray

    os.environ.setdefault("MUJOCO_GL", "egl")
    sys.path.insert(0, str(Path(__file__).parent))
    record = "--record" in sys.argv[1:]
    expert = expert_episode()
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    with tempfile.TemporaryDirectory() as folder:
        collected = collected_episodes(Path(folder) / "demos.zarr")
    ray.shutdown()
    step = train_step()
    if record:
        _save("expert", *expert)
        _save("collected", *collected)
        (REFERENCE / "train_step.json").write_text(json.dumps(step, indent=1, sort_keys=True) + "\n")
        print(f"recorded the reference in {REFERENCE}")
    else:
        problems = (
            compare_episode(*expert, *_load("expert"), "expert episode")
            + compare_collected(*collected, *_load("collected"))
            + compare_train_step(step, json.loads((REFERENCE / "train_step.json").read_text()))
        )
        print("\n".join(problems) or "as recorded")
