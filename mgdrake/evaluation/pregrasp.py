"""Pre-grasp evaluation in the style of the paper's Table II: Gen-Pl, Gen-Com, Gen-Geo.

``EvaluatePregrasp(sampler_kind, num_scenes, seed, out_dir)`` samples ``num_scenes`` unseen
placements per setting (``splits.SettingCombinations``, combinations taken in turn, from a
seeded draw of them for the procedural pairs, scenes
from ``SampleTabletopScene`` with seeds far from the synthesis tasks'), proposes
``grasps_per_scene`` pre-grasps on each with the diffusion sampler (or DFC), measures them
exactly, and, when the pre-grasp program is available, refines them and measures again. It
writes ``out_dir/pregrasp.json``::

    {"Gen-Pl": {"before": {"Q1", "Q1_paper", "Q1_ddg", "PN_mm", "div_deg",
                           "contact_ratio", "num_grasps"},
                "after": {... , "success_rate"} or null, "after_solved": {...} or null,
                "after_reason": str or null,
                "seconds_per_256": float, "seconds_per_256_method": str, "scenes": [...]},
     "Gen-Com": ..., "Gen-Geo": ..., "config": {...}}

and ``out_dir/pregrasp.md`` with the same numbers as a table. With ``hold``, the solved
pre-grasps also go through the six-direction hold test (``systems/hold_test.py``) and
"after_solved" gains "hold_rate" (all six held) and "hold_directions_mean". Each placement's
record goes to ``out_dir/scenes`` (reused by a later run with the same request: the
evaluation resumes) and its solved pre-grasps to ``out_dir/pregrasps``.

Definitions (``metrics``):
Q1 is the mean over grasps of the minimum over objects; PN_mm the mean over grasps of the
deepest penetration; div_deg the paper's Div over all grasps of the setting (std of each of
the 22 joints, averaged, degrees). Q1 uses each record's assigned contacts; Q1_paper is the
convention of the paper's lineage (``metrics.PaperQ1``: every link within 1 cm, friction 1,
torque length 0.1 m); Q1_ddg is Liu et al.'s generalised Q1, the one the paper cites and
that compares with its Table II (``generalized_q1.GeneralizedQ1``).

``seconds_per_256``: the wall time of one call sampling 256 pre-grasps on the setting's first
scene (``timing_batch``); with ``timing_batch=0`` it is extrapolated from the evaluation
calls (total seconds / total grasps x 256), which is said in ``seconds_per_256_method``.

"After" uses ``mgdrake.grasp.program.OptimizePreGrasps`` (or the ``refiner`` given); it is
null, with the reason, when refinement is off or the program raised. Every program result
counts, solved or not (its returned pre-grasp is the refined one or the last iterate);
``success_rate`` is the fraction the program reports solved, and ``after_solved`` measures
only those (what the proposal stage keeps: it drops the unsolved ones).

The ``apps/evaluate.py --pregrasp`` front end belongs to the evaluation app and should call
this function.
"""

import argparse
import functools
import json
import sys
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
import torch

from mgdrake.diffusion.sampler import DEFAULT_CHECKPOINT_DIR, DiffusionSampler
from mgdrake.diffusion.splits import PAPER_SETTINGS, SETTINGS, SettingCombinations
from mgdrake.diffusion.warm_start import WarmStartedDfcSampler
from mgdrake.errors import MgdrakeError
from mgdrake.executor import Executor
from mgdrake.grasp.metrics import DiversityDeg, GraspMetrics
from mgdrake.grasp.pregrasp import HandArrays, PreGrasp, SavePreGrasps
from mgdrake.grasp.program import OptimizePreGrasps
from mgdrake.grasp.proposals import SynthesizePreGrasps
from mgdrake.grasp.synthesis import SynthesisConfig
from mgdrake.hand.hand_model import HandModel
from mgdrake.provenance import FileSha256, RunProvenance, Stamped
from mgdrake.run_dir import AtomicWrite
from mgdrake.scene import SampleTabletopScene, TabletopScene
from systems.hold_test import HoldTestConfig, RunHoldTests

SAMPLER_KINDS = ("diffusion", "dfc", "diffusion+dfc")
# Evaluation scene seeds start here; synthesis task seeds are below 2**31 - 1 but are
# (seed * 1_000_003 + batch) for small seeds, far from this range.
_SCENE_SEED_BASE = 1_900_000_000


class EvaluationError(MgdrakeError, ValueError):
    """An evaluation request is invalid."""


@dataclass
class EvaluationSettings:
    """What ``EvaluatePregrasp`` ran with (recorded in the JSON).

    Attributes:
        sampler_kind: ``diffusion`` or ``dfc``.
        num_scenes: placements per setting.
        seed: base seed.
        grasps_per_scene: pre-grasps proposed per placement.
        timing_batch: batch size of the timing call (0: extrapolate).
        refine: run the pre-grasp program for "after".
        program_workers: parallel processes for the program.
        checkpoint_dir: the diffusion checkpoint.
        hold: the six-direction hold test ran on the solved pre-grasps.
    """

    sampler_kind: str
    num_scenes: int
    seed: int
    grasps_per_scene: int
    timing_batch: int
    refine: bool
    program_workers: int
    checkpoint_dir: str
    hold: bool = False


class DfcSampler:
    """DFC synthesis behind the sampler API: up to ``n`` accepted grasps (``palm_direction``
    is ignored; DFC has no palm-direction control).

    Args:
        config: a ``SynthesisConfig``; its batch size is set to ``n`` per call.
    """

    def __init__(self, config=None):
        self.config = config or SynthesisConfig()
        self.hand = HandModel()

    def sample(self, scene: TabletopScene, n: int, palm_direction=None,
               seed: int = 0) -> list[PreGrasp]:
        """The accepted grasps of one DFC batch of ``n`` chains."""
        return SynthesizePreGrasps(self.hand, scene, seed=seed,
                                   config=replace(self.config, batch_size=n), method="dfc",
                                   task_key=f"evaluate_s{seed}")


def MakeSampler(sampler_kind: str, *, checkpoint_dir: Path = DEFAULT_CHECKPOINT_DIR):
    """A sampler with ``sample(scene, n, palm_direction=None, seed=0)``.

    Raises:
        EvaluationError: an unknown kind.
        CheckpointError: no diffusion checkpoint.
    """
    if sampler_kind == "diffusion":
        return DiffusionSampler(checkpoint_dir)
    if sampler_kind == "dfc":
        return DfcSampler()
    if sampler_kind == "diffusion+dfc":
        return WarmStartedDfcSampler(checkpoint_dir)
    raise EvaluationError(f"unknown sampler {sampler_kind!r}; use one of {SAMPLER_KINDS}")


def ContactPointsW(hand: HandModel, pregrasps: list[PreGrasp]) -> np.ndarray:
    """(B, O, K, 3) world positions of each record's assigned contacts (same K throughout)."""
    link_index = hand.kinematics.link_index
    R, p, q = HandArrays(pregrasps)
    with torch.no_grad():
        R_WL, p_WL = hand.LinkPoses(torch.as_tensor(R, dtype=hand.dtype),
                                    torch.as_tensor(p, dtype=hand.dtype),
                                    torch.as_tensor(q, dtype=hand.dtype))
    R_WL, p_WL = R_WL.double().numpy(), p_WL.double().numpy()
    O = len(pregrasps[0].scene.objects)
    K = len(pregrasps[0].contacts[0].links) if pregrasps[0].contacts else 0
    out = np.zeros((len(pregrasps), O, K, 3))
    for b, g in enumerate(pregrasps):
        if len(g.contacts) != O or any(len(c.links) != K for c in g.contacts):
            raise EvaluationError(f"pre-grasp {b} has a different contact layout than the "
                                  f"first ({O} objects x {K} contacts)")
        for o, c in enumerate(g.contacts):
            for k, (link, x) in enumerate(zip(c.links, c.p_L)):
                i = link_index[link]
                out[b, o, k] = R_WL[b, i] @ np.asarray(x) + p_WL[b, i]
    return out


_MEASURED = ("Q1", "Q1_paper", "Q1_ddg", "PN_mm", "contact_ratio")


def MeasurePreGrasps(hand: HandModel, pregrasps: list[PreGrasp]) -> dict[str, np.ndarray]:
    """Exact Q1, Q1_paper, Q1_ddg, PN_mm and contact ratio of pre-grasps of one scene
    (``GraspMetrics``)."""
    if not pregrasps:
        return {k: np.zeros(0) for k in _MEASURED}
    scene = pregrasps[0].scene
    R, p, q = HandArrays(pregrasps)
    m = GraspMetrics(hand, R, p, q, ContactPointsW(hand, pregrasps), scene.Specs(),
                     [o.X_WO for o in scene.objects])
    return {k: np.asarray(m[k], float) for k in _MEASURED}


def _Summary(measured: list[dict[str, np.ndarray]], q: list[np.ndarray]) -> dict:
    def Mean(key):
        values = np.concatenate([m[key] for m in measured]) if measured else np.zeros(0)
        return float(values.mean()) if values.size else None

    joints = np.concatenate(q) if q else np.zeros((0, 22))
    return {"Q1": Mean("Q1"), "Q1_paper": Mean("Q1_paper"), "Q1_ddg": Mean("Q1_ddg"),
            "PN_mm": Mean("PN_mm"),
            "div_deg": DiversityDeg(joints) if len(joints) else None,
            "contact_ratio": Mean("contact_ratio"), "num_grasps": int(len(joints))}


def _Lists(measured: dict[str, np.ndarray]) -> dict[str, list[float]]:
    return {k: [float(x) for x in v] for k, v in measured.items()}


def _Arrays(lists: dict[str, list[float]]) -> dict[str, np.ndarray]:
    return {k: np.asarray(v, float) for k, v in lists.items()}


def _Joints(pregrasps: list[PreGrasp]) -> list[list[float]]:
    return [[float(x) for x in g.finger_positions] for g in pregrasps]


def _EvaluateScene(setting: str, i: int, combination, *, scene_seed: int, sample_seed: int,
                   grasps: int, sampler, hand: HandModel, refiner, program_workers: int,
                   hold: HoldTestConfig | None, pregrasps_dir: Path | None) -> dict:
    """One placement's record: what was proposed and measured, before and after the program
    (JSON-ready, so that a later run can resume from it). The program and the hold tests
    share ``program_workers``."""
    scene = SampleTabletopScene(list(combination), seed=scene_seed)
    start = time.perf_counter()
    proposed = sampler.sample(scene, grasps, seed=sample_seed)
    record = {"objects": list(combination), "seed": scene_seed, "proposed": len(proposed),
              "seconds": time.perf_counter() - start,
              "before": _Lists(MeasurePreGrasps(hand, proposed)),
              "q_before": _Joints(proposed), "refined": False, "refiner_error": None}
    if refiner is None or not proposed:
        return record
    try:
        results = refiner(proposed, workers=program_workers)
    except Exception as e:  # noqa: BLE001  (a program failure must not lose "before")
        record["refiner_error"] = f"the pre-grasp program raised {type(e).__name__}: {e}"
        return record
    refined = [r.pregrasp for r in results]
    solved = [r.pregrasp for r in results if r.success]
    record.update(refined=True, successes=sum(bool(r.success) for r in results),
                  attempts=len(results), after=_Lists(MeasurePreGrasps(hand, refined)),
                  q_after=_Joints(refined), kept=_Lists(MeasurePreGrasps(hand, solved)),
                  q_kept=_Joints(solved))
    if pregrasps_dir is not None and solved:
        SavePreGrasps(pregrasps_dir / f"{setting}_{i:03d}.yaml", solved)
    if hold is not None:
        held = RunHoldTests(solved, config=hold, workers=program_workers) if solved else []
        record["hold_directions"] = [r.directions_held for r in held]
        record["hold"] = [bool(r.hold) for r in held]
    return record


# Settings whose combinations are many pairs listed object by object (the procedural split's
# thousands): their placements take a seeded draw of them, not the first ones in turn, which
# would all share the first object.
_DRAWN_SETTINGS = ("Gen-Geo-P",)


def _Combinations(setting: str, seed: int) -> list[tuple[str, ...]]:
    combinations = SettingCombinations(setting)
    if setting in _DRAWN_SETTINGS:
        order = np.random.default_rng([seed, SETTINGS.index(setting)]).permutation(
            len(combinations))
        combinations = [combinations[k] for k in order]
    return combinations


def _EvaluateSetting(setting: str, s_index: int, *, sampler, hand: HandModel, refiner,
                     reason: str | None, num_scenes: int, seed: int, grasps_per_scene: int,
                     timing_batch: int, program_workers: int, say,
                     hold: HoldTestConfig | None = None, records_dir: Path | None = None,
                     request: dict | None = None):
    """One setting's entry; returns (entry, refiner, reason), the refiner dropped (with the
    reason) when it raised, so the remaining settings report "before" only.

    Each placement's record is kept in ``records_dir`` (with the request it answers) and
    reused by a later run with the same request, so an interrupted evaluation resumes."""
    combinations = _Combinations(setting, seed)
    records = []
    timing = None
    for i in range(num_scenes):
        combination = combinations[i % len(combinations)]
        scene_seed = _SCENE_SEED_BASE + 1_000_003 * seed + 10_007 * s_index + i
        if i == 0 and timing_batch > 0:
            start = time.perf_counter()
            sampler.sample(SampleTabletopScene(list(combination), seed=scene_seed),
                           timing_batch, seed=seed)
            timing = time.perf_counter() - start
        path = records_dir / f"{setting}_{i:03d}.json" if records_dir is not None else None
        key = dict(request or {}, setting=setting, index=i, refine=refiner is not None,
                   hold=None if hold is None else asdict(hold))
        record = None
        if path is not None and path.exists():
            saved = json.loads(path.read_text())
            record = saved["record"] if saved.get("request") == key else None
        if record is None:
            record = _EvaluateScene(
                setting, i, combination, scene_seed=scene_seed,
                sample_seed=seed * 7_919 + 1_009 * s_index + i, grasps=grasps_per_scene,
                sampler=sampler, hand=hand,
                refiner=refiner, program_workers=program_workers, hold=hold,
                pregrasps_dir=records_dir.parent / "pregrasps" if records_dir else None)
            if path is not None:
                AtomicWrite(path, json.dumps(Stamped({"request": key, "record": record},
                                                     started=RunProvenance())))
        if record["refiner_error"]:
            refiner, reason = None, record["refiner_error"]
        records.append(record)
        say(f"{setting} scene {i + 1}/{num_scenes} {'+'.join(combination)}: "
            f"{record['proposed']} proposed")
    return _SettingEntry(records, timing=timing, timing_batch=timing_batch,
                         grasps=num_scenes * grasps_per_scene,
                         grasps_per_scene=grasps_per_scene, refined=refiner is not None,
                         reason=reason), refiner, reason


def _SettingEntry(records: list[dict], *, timing: float | None, timing_batch: int, grasps: int,
                  grasps_per_scene: int, refined: bool, reason: str | None) -> dict:
    """A setting's entry from its placements' records."""
    def Part(name):
        return [_Arrays(r[name]) for r in records if r.get(name) is not None], [
            np.asarray(r["q_" + name], float).reshape(-1, 22) for r in records
            if r.get("q_" + name)]

    seconds = sum(r["seconds"] for r in records)
    entry = {"before": _Summary(*Part("before")), "after": None, "after_solved": None,
             "after_reason": reason,
             "seconds_per_256": timing if timing is not None else 256 * seconds / grasps,
             "seconds_per_256_method": f"one call of {timing_batch}" if timing is not None
             else f"extrapolated from calls of {grasps_per_scene}",
             "scenes": [{k: r[k] for k in ("objects", "seed", "proposed")} for r in records]}
    if refined:
        attempts = sum(r.get("attempts", 0) for r in records)
        entry["after"] = dict(_Summary(*Part("after")), success_rate=(
            sum(r.get("successes", 0) for r in records) / attempts if attempts else None))
        entry["after_solved"] = _Summary(*Part("kept"))
        entry["after_reason"] = None
        if any("hold_directions" in r for r in records):
            counts = np.array([c for r in records for c in r.get("hold_directions", [])])
            held = np.array([h for r in records for h in r.get("hold", [])], float)
            entry["after_solved"].update(
                hold_rate=float(held.mean()) if held.size else None,
                hold_directions_mean=float(counts.mean()) if counts.size else None)
    return entry


def EvaluatePregrasp(sampler_kind: str, num_scenes: int, seed: int, out_dir: Path, *,
                     grasps_per_scene: int = 16, timing_batch: int = 256,
                     refine: bool = True, program_workers: int = 1,
                     checkpoint_dir: Path = DEFAULT_CHECKPOINT_DIR,
                     settings: tuple[str, ...] = PAPER_SETTINGS, sampler=None, refiner=None,
                     progress=None, executor: Executor | None = None,
                     hold: HoldTestConfig | None = None) -> dict:
    """Evaluates a pre-grasp sampler on Gen-Pl, Gen-Com and Gen-Geo (module docstring; also
    Gen-Geo-P when ``settings`` names it).

    Args:
        sampler_kind: ``diffusion`` or ``dfc``.
        num_scenes: placements per setting.
        seed: base seed (scenes and sampling).
        out_dir: where ``pregrasp.json`` and ``pregrasp.md`` go.
        grasps_per_scene: pre-grasps per placement.
        timing_batch: batch of the timing call (0: extrapolate from the evaluation calls).
        refine: run the pre-grasp program for "after" when it is available.
        program_workers: its parallel processes.
        checkpoint_dir: the diffusion checkpoint.
        settings: which settings.
        sampler: a ready sampler object (overrides ``sampler_kind``'s default one).
        refiner: ``f(pregrasps, workers=) -> results with .pregrasp and .success`` to use
            instead of the program's ``OptimizePreGrasps``.
        progress: optional callable taking a line of text.
        executor: runs the program's grasps (e.g. as Ray tasks; left open) instead of
            ``program_workers`` local processes.
        hold: also run the six-direction hold test (``systems/hold_test.py``) on the solved
            pre-grasps with these settings (``program_workers`` processes); their
            "after_solved" then has "hold_rate" and "hold_directions_mean".

    Each placement's record is written to ``out_dir/scenes`` and its solved pre-grasps to
    ``out_dir/pregrasps``; a later call with the same request and ``out_dir`` reuses the
    records, so an interrupted evaluation resumes (use a new ``out_dir`` after a code change).

    Returns:
        The JSON dictionary that was written.

    Raises:
        EvaluationError: unknown setting or kind, or num_scenes < 1.
        CheckpointError: no diffusion checkpoint.
    """
    if num_scenes < 1:
        raise EvaluationError(f"num_scenes must be at least 1, got {num_scenes}")
    unknown = [s for s in settings if s not in SETTINGS]
    if unknown:
        raise EvaluationError(f"unknown settings {unknown}; use {SETTINGS}")
    sampler = sampler or MakeSampler(sampler_kind, checkpoint_dir=checkpoint_dir)
    hand = HandModel(dtype=torch.float64)
    if not refine:
        refiner, reason = None, "refinement not requested"
    else:
        refiner, reason = refiner or functools.partial(OptimizePreGrasps,
                                                       executor=executor), None
    say = progress or (lambda line: None)
    started = RunProvenance()
    report: dict = {"config": asdict(EvaluationSettings(
        sampler_kind=sampler_kind, num_scenes=num_scenes, seed=seed,
        grasps_per_scene=grasps_per_scene, timing_batch=timing_batch, refine=refine,
        program_workers=program_workers, checkpoint_dir=str(checkpoint_dir),
        hold=hold is not None))}
    out_dir = Path(out_dir)
    (out_dir / "scenes").mkdir(parents=True, exist_ok=True)
    (out_dir / "pregrasps").mkdir(exist_ok=True)
    # What a placement's record answers: a record made for another request is made again.
    request = {"sampler_kind": sampler_kind, "sampler": type(sampler).__name__,
               "refiner": getattr(getattr(refiner, "func", refiner), "__name__",
                                  type(refiner).__name__),
               # The weights' digest, not the directory's path: a record answers the same
               # request from any checkout (DFC reads no checkpoint).
               "checkpoint_sha256": (FileSha256(checkpoint_dir) if sampler_kind != "dfc"
                                     else None),
               "seed": seed, "grasps_per_scene": grasps_per_scene}
    for s_index, setting in enumerate(settings):
        report[setting], refiner, reason = _EvaluateSetting(
            setting, s_index, sampler=sampler, hand=hand, refiner=refiner, reason=reason,
            num_scenes=num_scenes, seed=seed, grasps_per_scene=grasps_per_scene,
            timing_batch=timing_batch, program_workers=program_workers, say=say, hold=hold,
            records_dir=out_dir / "scenes", request=request)
    checkpoints = [checkpoint_dir] if sampler_kind != "dfc" else []
    (out_dir / "pregrasp.json").write_text(json.dumps(
        Stamped(report, started=started, checkpoints=checkpoints), indent=1))
    (out_dir / "pregrasp.md").write_text(MarkdownTable(report))
    return report


def _SolvedCell(entry: dict | None) -> str:
    if not entry or entry.get("PN_mm") is None:
        return "n/a"
    ddg = entry.get("Q1_ddg")  # absent from reports written before it was measured
    hold = entry.get("hold_rate")  # only where the hold test ran
    return (f"{entry['Q1_paper']:.3f} / {'n/a' if ddg is None else f'{ddg:.3f}'} / "
            f"{entry['PN_mm']:.2f}" + ("" if hold is None else f" / hold {hold:.1%}"))


def MarkdownTable(report: dict) -> str:
    """The report as a Markdown table (before -> after per metric)."""

    def Cell(entry, key, digits):
        b = entry["before"].get(key)
        a = entry["after"].get(key) if entry["after"] else None
        text = "n/a" if b is None else f"{b:.{digits}f}"
        return text + (f" -> {a:.{digits}f}" if a is not None else "")

    config = report["config"]
    lines = [f"Pre-grasp evaluation: sampler `{config['sampler_kind']}`, "
             f"{config['num_scenes']} scenes x {config['grasps_per_scene']} grasps per "
             f"setting, seed {config['seed']}. Cells: before -> after the program.", "",
             "| setting | Q1 | Q1 (paper's convention) | Q1 (Liu et al.) | PN (mm) | Div (deg) "
             "| contact ratio | s / 256 | after | solved only: Q1 (paper's) / Q1 (Liu et al.) / "
             "PN (mm) [/ hold rate] |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for setting in SETTINGS:
        if setting not in report:
            continue
        e = report[setting]
        after = (f"solved {e['after']['success_rate']:.0%}" if e["after"] and
                 e["after"].get("success_rate") is not None else e.get("after_reason") or "")
        t = e["seconds_per_256"]
        lines.append(f"| {setting} | {Cell(e, 'Q1', 3)} | {Cell(e, 'Q1_paper', 3)} | "
                     f"{Cell(e, 'Q1_ddg', 3)} | "
                     f"{Cell(e, 'PN_mm', 2)} | "
                     f"{Cell(e, 'div_deg', 2)} | {Cell(e, 'contact_ratio', 2)} | "
                     f"{'n/a' if t is None else f'{t:.1f}'} | {after} | "
                     f"{_SolvedCell(e.get('after_solved'))} |")
    return "\n".join(lines) + "\n"


def EvaluateAblation(checkpoints: dict[str, Path], num_scenes: int, seed: int, out_dir: Path,
                     **kwargs) -> dict:
    """The paper's Table III a side by side: each checkpoint evaluated on Gen-Pl.

    Train the rows with ``apps/train_diffusion.py`` (same data and steps): the default
    (keypoints, object embedding), ``--representation joints`` ("Joint Angles") and
    ``--no-object-embedding`` ("w/o Obj Embd"); "w/o Refinement" is the "before" column.

    Args:
        checkpoints: row name -> checkpoint directory.
        num_scenes, seed, **kwargs: as for ``EvaluatePregrasp`` (same scenes for every row).
        out_dir: gets ``ablation.json``, ``ablation.md`` and one sub-directory per row.

    Returns:
        {row: the row's Gen-Pl entry}.
    """
    rows, started = {}, RunProvenance()
    for name, directory in checkpoints.items():
        report = EvaluatePregrasp("diffusion", num_scenes, seed, Path(out_dir) / name,
                                  checkpoint_dir=Path(directory), settings=("Gen-Pl",),
                                  **kwargs)
        rows[name] = report["Gen-Pl"]
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    (Path(out_dir) / "ablation.json").write_text(json.dumps(
        Stamped(rows, started=started, checkpoints=list(checkpoints.values())), indent=1))
    lines = ["| setting | Q1 before | Q1 after | PN before (mm) | PN after (mm) | Div (deg) |",
             "|---|---|---|---|---|---|"]

    def Number(entry, key, digits):
        value = entry.get(key) if entry else None
        return "n/a" if value is None else f"{value:.{digits}f}"

    for name, e in rows.items():
        lines.append(f"| {name} | {Number(e['before'], 'Q1', 3)} | {Number(e['after'], 'Q1', 3)}"
                     f" | {Number(e['before'], 'PN_mm', 2)} | {Number(e['after'], 'PN_mm', 2)}"
                     f" | {Number(e['before'], 'div_deg', 2)} |")
    (Path(out_dir) / "ablation.md").write_text("\n".join(lines) + "\n")
    return rows


def AddPregraspArguments(parser) -> None:
    """Adds the pre-grasp evaluation options (``--seed`` and ``--out`` are the caller's)."""
    group = parser.add_argument_group("pre-grasp evaluation (--pregrasp)")
    group.add_argument("--sampler", choices=SAMPLER_KINDS, default="diffusion")
    group.add_argument("--num-scenes", type=int, default=8, help="placements per setting")
    group.add_argument("--grasps-per-scene", type=int, default=16)
    group.add_argument("--timing-batch", type=int, default=256)
    group.add_argument("--no-refine", action="store_true", help="skip the pre-grasp program")
    group.add_argument("--program-workers", type=int, default=1)
    group.add_argument("--checkpoint", type=Path, default=DEFAULT_CHECKPOINT_DIR,
                       help="diffusion checkpoint directory")
    group.add_argument("--settings", default=",".join(PAPER_SETTINGS),
                       help="comma-separated subset of " + ",".join(SETTINGS))
    group.add_argument("--hold", action="store_true",
                       help="run the six-direction hold test on the solved pre-grasps")


def RunPregraspEvaluation(args, *, executor: Executor | None = None) -> dict:
    """Runs ``EvaluatePregrasp`` from parsed ``AddPregraspArguments`` (+ ``--seed``, ``--out``),
    the program on ``executor`` if given."""
    return EvaluatePregrasp(args.sampler, args.num_scenes, args.seed, args.out,
                            grasps_per_scene=args.grasps_per_scene,
                            timing_batch=args.timing_batch, refine=not args.no_refine,
                            program_workers=args.program_workers,
                            checkpoint_dir=args.checkpoint,
                            settings=tuple(s for s in args.settings.split(",") if s),
                            progress=lambda line: print(line, file=sys.stderr, flush=True),
                            executor=executor,
                            hold=HoldTestConfig() if args.hold else None)


def main(argv: list[str] | None = None) -> int:
    """``python -m mgdrake.evaluation.pregrasp``: the same as ``apps/evaluate.py --pregrasp``.

    Args:
        argv: the arguments (default ``sys.argv[1:]``).

    Returns:
        0, or 2 on an MgdrakeError (printed without a traceback).
    """
    parser = argparse.ArgumentParser(prog="python -m mgdrake.evaluation.pregrasp",
                                     description="Pre-grasp evaluation (paper Table II).")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, required=True)
    AddPregraspArguments(parser)
    args = parser.parse_args(argv)
    try:
        RunPregraspEvaluation(args)
    except MgdrakeError as e:
        print(f"evaluate: error: {e}", file=sys.stderr)
        return 2
    print((args.out / "pregrasp.md").read_text())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
