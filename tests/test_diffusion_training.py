"""Diffusion training, checkpoints, resume, and the sampler API on a tiny model."""

import shutil

import numpy as np
import pytest
import torch

from mgdrake.diffusion import checkpoint
from mgdrake.diffusion.config import (
    CheckpointError,
    DenoiserConfig,
    DiffusionConfig,
    DiffusionError,
    EncoderConfig,
    ScheduleConfig,
    TrainConfig,
)
from mgdrake.diffusion.data import BuildExamples
from mgdrake.diffusion.pointcloud import ObjectPointBank
from mgdrake.diffusion.representation import HandRepresentation
from mgdrake.diffusion.sampler import DiffusionSampler
from mgdrake.diffusion.splits import HELD_OUT_PAIRS, IsHeldOut, IsTrainingCombination
from mgdrake.diffusion.toy_data import ToyGraspBatch
from mgdrake.diffusion.train import Trainer
from mgdrake.grasp.pregrasp import PreGrasp
from mgdrake.hand.hand_model import HandModel
from mgdrake.objects import ObjectNames

from conftest import LoadApp


def TinyConfig(**train) -> DiffusionConfig:
    return DiffusionConfig(
        point_bank_size=128,
        encoder=EncoderConfig(num_points=48, num_centres=[12, 4], radii=[0.02, 0.04],
                              num_neighbours=[8, 8], widths=[16, 32], views_per_object=4),
        denoiser=DenoiserConfig(width=32, depth=1, heads=2, object_embedding_width=8,
                                max_objects=2),
        schedule=ScheduleConfig(num_steps=20, sampling_steps=10),
        train=TrainConfig(**{"steps": 200, "batch_size": 8, "learning_rate": 3e-3,
                             "warmup_steps": 5, "log_every": 1000, "checkpoint_every": 1000,
                             "validation_fraction": 0.0, **train})).Validate()


@pytest.fixture(scope="module", autouse=True)
def one_thread():
    """One torch thread: on a shared 2-core machine more threads only contend."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="module")
def hand():
    return HandModel(dtype=torch.float64)


@pytest.fixture(scope="module")
def batches(hand):
    return [ToyGraspBatch(["duck", "cube"], 6, seed=1, hand=hand),
            ToyGraspBatch(["pear"], 4, seed=2, hand=hand)]


def Examples(config, batches, hand):
    representation = HandRepresentation(config.representation, hand)
    return BuildExamples(batches, config=config, representation=representation,
                         bank=ObjectPointBank(bank_size=config.point_bank_size, seed=0)
                         ), representation


def test_examples_are_canonical_and_padded(batches, hand):
    config = TinyConfig()
    examples, representation = Examples(config, batches, hand)
    assert examples.x0.shape == (10, 93) and examples.X_CO.shape == (10, 2, 4, 4)
    assert examples.mask.sum(1).tolist() == [2] * 6 + [1] * 4
    # The objects of each example are centred in the canonical frame.
    p = examples.X_CO[..., :2, 3]
    assert torch.allclose(p[:6].mean(1), torch.zeros(2), atol=1e-6)
    assert torch.allclose(p[6:, 0], torch.zeros(2), atol=1e-6)


def test_tiny_model_overfits_a_tiny_dataset(batches, hand, tmp_path):
    torch.manual_seed(0)
    for representation in ("keypoints", "joints", "keypoints+surface"):
        config = TinyConfig(steps=250)
        config.representation = representation.split("+")[0]
        config.denoiser.surface_features = representation.endswith("surface")
        examples, rep = Examples(config, batches, hand)
        trainer = Trainer(config=config, examples=examples, token_shape=rep.token_shape,
                          out_dir=tmp_path / representation)
        losses = [trainer.TrainStep() for _ in range(250)]
        first, last = np.mean(losses[:20]), np.mean(losses[-20:])
        assert last < 0.5 * first, (representation, first, last)


def test_surface_features_locate_the_nearest_surface():
    from mgdrake.diffusion.model import SURFACE_FEATURE_SCALE_M, SurfaceFeatures
    from mgdrake.diffusion.surface import ObjectSurfaces

    g = torch.Generator().manual_seed(0)
    sphere = torch.nn.functional.normalize(torch.randn(4000, 3, generator=g), dim=1) * 0.03
    surface = ObjectSurfaces.FromClouds(
        torch.stack([sphere, sphere + torch.tensor([0.5, 0.0, 0.0])])[None])  # (1, 2, S, 3)
    keypoints = torch.tensor([[[0.0, 0.0, 0.04], [0.0, 0.0, 0.02], [0.5, 0.0, -0.035]]])
    f = SurfaceFeatures(keypoints, surface, torch.tensor([[True, True]])) * SURFACE_FEATURE_SCALE_M
    # Outside 1 cm above the first sphere, inside it by 1 cm, 5 mm below the second.
    torch.testing.assert_close(f[0, :, 3], torch.tensor([0.01, 0.01, 0.005]), atol=2e-3, rtol=0)
    torch.testing.assert_close(f[0, :, 4], torch.tensor([0.01, -0.01, 0.005]), atol=2e-3, rtol=0)
    torch.testing.assert_close(f[0, 0, :3], torch.tensor([0.0, 0.0, -0.01]), atol=2e-3, rtol=0)
    # A padded object slot is ignored.
    f = SurfaceFeatures(keypoints, surface, torch.tensor([[True, False]])) * SURFACE_FEATURE_SCALE_M
    assert f[0, 2, 3] > 0.09  # the third keypoint is now far from every real object


def test_object_frame_trees_find_the_brute_force_nearest_points():
    """The sampler's k-d trees (keypoints moved into each object's frame) and training's
    brute force over the posed clouds give the same nearest points and centroids."""
    from mgdrake.diffusion.surface import ObjectSurfaces
    from mgdrake.hand.rotation import MatrixFromRot6d

    g = torch.Generator().manual_seed(1)
    bank = torch.randn(3, 500, 3, generator=g) * 0.03  # 3 bank objects
    bank_index = torch.tensor([[0, 2], [1, 1], [2, 0], [0, 0]])  # (B=4, O=2)
    X_CO = torch.eye(4).repeat(4, 2, 1, 1)
    X_CO[..., :3, :3] = MatrixFromRot6d(torch.randn(8, 6, generator=g)).reshape(4, 2, 3, 3)
    X_CO[..., :3, 3] = torch.randn(4, 2, 3, generator=g) * 0.05
    keypoints = torch.randn(4, 31, 3, generator=g) * 0.06
    brute = ObjectSurfaces.FromBank(bank, bank_index, X_CO, trees=False)
    trees = ObjectSurfaces.FromBank(bank, bank_index, X_CO, trees=True)
    (d_b, p_b), (d_t, p_t) = brute.Nearest(keypoints), trees.Nearest(keypoints)
    torch.testing.assert_close(d_t, d_b, atol=1e-6, rtol=0)
    torch.testing.assert_close(p_t, p_b, atol=1e-6, rtol=0)
    torch.testing.assert_close(trees.Centroids(), brute.Centroids(), atol=1e-6, rtol=0)


def test_surface_features_need_keypoints():
    config = TinyConfig()
    config.denoiser.surface_features = True
    config.representation = "joints"
    with pytest.raises(DiffusionError, match="surface_features"):
        config.Validate()


def test_resume_gives_identical_next_step_loss(batches, hand, tmp_path):
    config = TinyConfig(steps=4, checkpoint_every=3)
    examples, rep = Examples(config, batches, hand)
    out = tmp_path / "ckpt"
    first = Trainer(config=config, examples=examples, token_shape=rep.token_shape, out_dir=out)
    for _ in range(3):
        first.TrainStep()
    first.Save()
    expected = first.TrainStep()
    resumed = Trainer(config=config, examples=examples, token_shape=rep.token_shape,
                      out_dir=out)
    assert resumed.step == 3
    assert resumed.TrainStep() == expected
    for a, b in zip(first.ema.state_dict().values(), resumed.ema.state_dict().values()):
        assert torch.equal(a, b)
    # Changing the model under an existing checkpoint is refused.
    changed = TinyConfig(steps=4)
    changed.denoiser.width = 64
    with pytest.raises(DiffusionError, match="different config"):
        Trainer(config=changed, examples=examples, token_shape=rep.token_shape, out_dir=out)


@pytest.fixture(scope="module")
def trained_checkpoint(batches, hand, tmp_path_factory):
    out = tmp_path_factory.mktemp("diffusion") / "ckpt"
    config = TinyConfig(steps=10)
    examples, rep = Examples(config, batches, hand)
    Trainer(config=config, examples=examples, token_shape=rep.token_shape,
            out_dir=out).Run()
    return out


def test_fine_tuning_starts_from_the_checkpoint_weights(trained_checkpoint, batches, hand,
                                                        tmp_path):
    config = TinyConfig(steps=3, learning_rate=1e-3)  # the train section may differ
    examples, rep = Examples(config, batches, hand)
    _, weights = checkpoint.LoadSamplerWeights(trained_checkpoint)
    tuned = Trainer(config=config, examples=examples, token_shape=rep.token_shape,
                    out_dir=tmp_path / "tuned", init_from=trained_checkpoint)
    for module in (tuned.model, tuned.ema):
        for name, value in module.state_dict().items():
            assert torch.equal(value, weights[name]), name
    fresh = Trainer(config=config, examples=examples, token_shape=rep.token_shape,
                    out_dir=tmp_path / "fresh")
    generator = lambda: torch.Generator().manual_seed(3)
    index = torch.arange(len(examples))
    with torch.no_grad():
        assert float(tuned.Loss(tuned.ema, index, generator())) < float(
            fresh.Loss(fresh.ema, index, generator()))
    tuned.Run()
    assert checkpoint.ReadState(tmp_path / "tuned")["init_from"] == str(trained_checkpoint)
    other = TinyConfig(steps=3)
    other.denoiser.width = 64
    with pytest.raises(DiffusionError, match="different model"):
        Trainer(config=other, examples=examples, token_shape=rep.token_shape,
                out_dir=tmp_path / "other", init_from=trained_checkpoint)


def test_checkpoint_files_are_safetensors_and_yaml(trained_checkpoint):
    names = {p.name for p in trained_checkpoint.iterdir()}
    assert {"config.yaml", "weights.safetensors", "state.json", "log.csv"} <= names
    assert not list(trained_checkpoint.rglob("*.pt")) and not list(trained_checkpoint.rglob(
        "*.pkl"))
    config = DiffusionConfig.Load(trained_checkpoint / "config.yaml")
    assert config.train.steps == 10 and config.denoiser.width == 32


def test_sampler_is_deterministic_by_seed(batches, hand, trained_checkpoint):
    sampler = DiffusionSampler(trained_checkpoint)
    scene = ToyScene(batches[0], hand)
    a = sampler.sample(scene, 3, seed=5)
    b = sampler.sample(scene, 3, seed=5)
    c = sampler.sample(scene, 3, seed=6)
    assert [p.q for p in a] == [p.q for p in b]
    assert [p.palm_translation for p in a] == [p.palm_translation for p in b]
    assert [p.q for p in a] != [p.q for p in c]
    for p in a:
        assert isinstance(p, PreGrasp) and len(p.contacts) == 2
        assert all(len(c.links) == 3 for c in p.contacts)
        q = torch.tensor([p.q], dtype=torch.float64)
        assert float(hand.JointLimitViolation(q)) == 0.0
        assert torch.allclose(hand.ApplyCoupling(q), q)
        assert p.provenance["method"] == "diffusion"
        PreGrasp.from_yaml(p.to_yaml())  # a valid, serialisable record
    directed = sampler.sample(scene, 2, palm_direction=[0.0, 1.0, 0.0], seed=5)
    assert len(directed) == 2
    with pytest.raises(DiffusionError, match="vertical"):
        sampler.sample(scene, 1, palm_direction=[0.0, 0.0, -1.0])


def test_sampler_with_surface_features(batches, hand, tmp_path):
    config = TinyConfig(steps=3)
    config.denoiser.surface_features = True
    examples, rep = Examples(config, batches, hand)
    Trainer(config=config, examples=examples, token_shape=rep.token_shape,
            out_dir=tmp_path / "surface").Run()
    sampler = DiffusionSampler(tmp_path / "surface")
    assert sampler.model.surface_in is not None
    scene = ToyScene(batches[0], hand)
    a, b = sampler.sample(scene, 2, seed=1), sampler.sample(scene, 2, seed=1)
    assert [p.q for p in a] == [p.q for p in b] and len(a) == 2


def test_warm_started_dfc_starts_one_chain_at_each_diffusion_sample(
        batches, hand, trained_checkpoint, monkeypatch):
    from mgdrake.diffusion import warm_start
    from mgdrake.grasp.synthesis import SynthesisConfig

    scene = ToyScene(batches[0], hand)
    proposals = DiffusionSampler(trained_checkpoint).sample(scene, 3, seed=5)
    initial = warm_start.InitialGraspsOf(proposals)
    for g, R, p, q in zip(proposals, initial.R_WH, initial.p_WH, initial.q):
        np.testing.assert_allclose(R.numpy(), g.X_WH.rotation().matrix(), atol=1e-12)
        np.testing.assert_allclose(p.numpy(), g.X_WH.translation(), atol=1e-12)
        np.testing.assert_allclose(q.numpy(), g.q, atol=1e-12)
    calls = []
    monkeypatch.setattr(warm_start, "SynthesizePreGrasps",
                        lambda hand, scene, **kwargs: calls.append(kwargs) or [])
    sampler = warm_start.WarmStartedDfcSampler(
        trained_checkpoint, config=SynthesisConfig(batch_size=64, langevin_steps=7))
    assert sampler.sample(scene, 3, seed=5) == []
    [call] = calls
    assert call["config"].batch_size == 3 and call["config"].langevin_steps == 7
    assert call["method"] == "diffusion+dfc" and call["seed"] == 5
    for a, b in zip((call["initial"].R_WH, call["initial"].p_WH, call["initial"].q),
                    (initial.R_WH, initial.p_WH, initial.q)):
        assert torch.equal(a, b)


def ToyScene(batch, hand):
    from mgdrake.grasp.pregrasp import PreGraspsFromBatch
    return PreGraspsFromBatch(batch.Select([0]), hand.link_names)[0].scene


def test_missing_or_corrupt_checkpoint_says_how_to_train(trained_checkpoint, tmp_path):
    with pytest.raises(CheckpointError, match="apps/train_diffusion.py"):
        DiffusionSampler(tmp_path / "nothing")
    broken = tmp_path / "broken"
    shutil.copytree(trained_checkpoint, broken)
    (broken / checkpoint.WEIGHTS_NAME).write_bytes(b"not a safetensors file")
    with pytest.raises(CheckpointError, match="corrupt.*apps/train_diffusion.py"):
        DiffusionSampler(broken)
    shutil.copy(trained_checkpoint / checkpoint.WEIGHTS_NAME, broken / checkpoint.WEIGHTS_NAME)
    (broken / checkpoint.CONFIG_NAME).write_text("representation: [not, a, string]\n")
    with pytest.raises(CheckpointError, match="apps/train_diffusion.py"):
        DiffusionSampler(broken)


def test_held_out_pairs_cover_every_training_object():
    train = set(ObjectNames(split="train"))
    assert len(HELD_OUT_PAIRS) == 8
    assert {n for p in HELD_OUT_PAIRS for n in p} == train
    assert IsHeldOut(("mouse", "bulb")) and not IsTrainingCombination(("mouse", "bulb"))
    assert IsTrainingCombination(("bulb", "bulb")) and IsTrainingCombination(("duck",))
    assert not IsTrainingCombination(("bottle", "duck"))


def test_evaluation_writes_the_settings_table(trained_checkpoint, tmp_path):
    from mgdrake.evaluation.pregrasp import EvaluatePregrasp

    report = EvaluatePregrasp("diffusion", 1, 0, tmp_path, grasps_per_scene=2,
                              timing_batch=0, refine=False, checkpoint_dir=trained_checkpoint,
                              settings=("Gen-Geo",))
    entry = report["Gen-Geo"]
    assert set(entry["before"]) >= {"Q1", "Q1_paper", "Q1_ddg", "PN_mm", "div_deg"}
    assert entry["before"]["num_grasps"] == 2 and entry["before"]["PN_mm"] >= 0
    assert entry["after"] is None and "not requested" in entry["after_reason"]
    assert entry["seconds_per_256"] > 0
    assert entry["scenes"][0]["objects"][0] in ObjectNames(split="ood")
    assert (tmp_path / "pregrasp.json").exists() and "Gen-Geo" in (
        tmp_path / "pregrasp.md").read_text()


def test_evaluation_after_the_program_and_when_it_fails(trained_checkpoint, tmp_path):
    from types import SimpleNamespace

    from mgdrake.evaluation.pregrasp import EvaluatePregrasp, MeasurePreGrasps

    seen = []

    def FirstSolved(pregrasps, workers):
        seen.extend(pregrasps)
        return [SimpleNamespace(pregrasp=p, success=i == 0) for i, p in enumerate(pregrasps)]

    def Broken(pregrasps, workers):
        raise RuntimeError("solver exploded")

    common = dict(grasps_per_scene=2, timing_batch=0, checkpoint_dir=trained_checkpoint,
                  settings=("Gen-Geo",))
    report = EvaluatePregrasp("diffusion", 1, 0, tmp_path / "a", refiner=FirstSolved,
                              **common)
    entry = report["Gen-Geo"]
    assert entry["after"]["success_rate"] == 0.5 and entry["after_reason"] is None
    assert entry["after"]["PN_mm"] == entry["before"]["PN_mm"]
    # "after_solved" measures the solved result only (the first pre-grasp, unchanged here).
    first = MeasurePreGrasps(HandModel(dtype=torch.float64), seen[:1])
    assert entry["after_solved"]["num_grasps"] == 1
    assert entry["after_solved"]["PN_mm"] == pytest.approx(float(first["PN_mm"][0]))
    report = EvaluatePregrasp("diffusion", 1, 0, tmp_path / "b", refiner=Broken, **common)
    assert report["Gen-Geo"]["after"] is None
    assert "solver exploded" in report["Gen-Geo"]["after_reason"]


def test_train_app_resumes_and_writes_a_model_card(batches, tmp_path):
    from mgdrake.dataset.store import WriteShard

    app = LoadApp("train_diffusion")
    data, out, config = tmp_path / "data", tmp_path / "out", tmp_path / "tiny.yaml"
    WriteShard(data, "toy_duck_cube", batches[0])
    WriteShard(data, "toy_bulb_mouse", ToyGraspBatch(["bulb", "mouse"], 3, seed=3))  # held out
    config.write_text(TinyConfig().to_yaml())
    args = ["--data", str(data), "--out", str(out), "--config", str(config), "--log-every", "2"]
    assert app.main([*args, "--steps", "2"]) == 0
    assert app.main([*args, "--steps", "4"]) == 0  # resumes at step 2
    steps = [line.split(",")[0] for line in (out / "log.csv").read_text().splitlines()[1:]]
    assert steps == ["2", "4"]
    card = (out / "MODEL_CARD.md").read_text()
    assert "6 training records" in card and "bulb+mouse" not in card and "proxy" in card
    assert app.main([*args, "--steps", "6", "--representation", "joints"]) == 2
    tuned = tmp_path / "tuned"
    assert app.main([*args[:2], "--out", str(tuned), *args[4:], "--steps", "2",
                     "--init-from", str(out)]) == 0
    assert f"Fine-tuned from:** the weights of `{out}`" in (tuned / "MODEL_CARD.md").read_text()
