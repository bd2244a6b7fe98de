"""Reflow: the student's few steps land nearer the teacher's many than the teacher's few do,
the pairs read back, a stopped run resumes exactly, bad settings are refused."""

import numpy as np
import pytest
import torch
from tiny_policy import tiny_config

from icgrasp_ros.model.flow_matching import FlowState
from icgrasp_ros.model.policy import GraspPolicy
from icgrasp_ros.model.scene_encoder import build_scene_graph
from icgrasp_ros.training import reflow
from icgrasp_ros.training.reflow import Pairs, ReflowConfig, reflow_loss, teacher_pairs

CFG = ReflowConfig(grasps=8, teacher_steps=8, student_steps=2, batch_scenes=2, batch_grasps=8)


def _teacher() -> GraspPolicy:
    torch.manual_seed(0)
    return GraspPolicy(tiny_config(context=True)).eval()


def _clouds(n: int = 2) -> list[np.ndarray]:
    rng = np.random.default_rng(0)
    return [rng.normal(scale=0.04, size=(300, 3)) * [1.0, 0.6, 0.3] for _ in range(n)]


def _endpoints(policy, pairs: Pairs, steps: int) -> FlowState:
    pc = policy.config
    with torch.inference_mode():
        outs = [
            policy.sample(
                policy.encode_scene(build_scene_graph([c], pc.num_points, pc.level_sizes)),
                FlowState(pairs.x0.R[s], pairs.x0.p[s], pairs.x0.w[s]),
                steps,
            )
            for s, c in enumerate(pairs.clouds)
        ]
    return FlowState(*(torch.stack([getattr(o, f) for o in outs]) for f in ("R", "p", "w")))


def test_the_students_few_steps_land_nearer_the_teachers_many_than_the_teachers_few():
    teacher = _teacher()
    pairs = teacher_pairs(teacher, _clouds(), CFG)
    assert pairs.x0.p.shape == pairs.x1.p.shape == (2, CFG.grasps, 3)
    student = GraspPolicy(teacher.config)
    student.load_state_dict(teacher.state_dict())
    student.context_encoder.requires_grad_(False)
    params = [p for p in student.parameters() if p.requires_grad]
    opt = torch.optim.Adam(params, lr=3e-3)
    rng, gen = np.random.default_rng(0), torch.Generator().manual_seed(0)
    student.train()
    for _ in range(150):
        loss = reflow_loss(student, pairs, CFG, rng, gen)
        opt.zero_grad(), loss.backward(), opt.step()
    student.eval()
    gap = lambda x: float((x.p - pairs.x1.p).norm(dim=-1).mean())
    few_teacher = gap(_endpoints(teacher, pairs, CFG.student_steps))
    few_student = gap(_endpoints(student, pairs, CFG.student_steps))
    assert few_student < 0.7 * few_teacher
    # the context encoder did not train
    for a, b in zip(student.context_encoder.parameters(), teacher.context_encoder.parameters()):
        assert torch.equal(a, b)


def test_pairs_read_back(tmp_path):
    pairs = teacher_pairs(_teacher(), _clouds(), CFG)
    pairs.save(tmp_path / "pairs.pt")
    back = Pairs.load(tmp_path / "pairs.pt")
    assert all(np.array_equal(a, b) for a, b in zip(pairs.clouds, back.clouds))
    for f in ("R", "p", "w"):
        assert torch.equal(getattr(pairs.x1, f), getattr(back.x1, f))


def test_a_stopped_run_resumes_to_the_same_student(tmp_path, monkeypatch):
    teacher = _teacher()
    teacher.save(tmp_path / "teacher.pt")
    pairs = teacher_pairs(teacher, _clouds(3), CFG)
    monkeypatch.setattr(reflow, "_pairs", lambda *a: pairs)
    settings = dict(checkpoint=str(tmp_path / "teacher.pt"), checkpoint_every=2)
    straight = ReflowConfig(**{**vars(CFG), **settings, "steps": 4})
    reflow.run_reflow(straight, tmp_path / "straight", progress=False)
    reflow.run_reflow(ReflowConfig(**{**vars(straight), "steps": 2}), tmp_path / "cut", False)
    reflow.run_reflow(straight, tmp_path / "cut", progress=False)
    a = GraspPolicy.load(tmp_path / "straight" / "student.pt")
    b = GraspPolicy.load(tmp_path / "cut" / "student.pt")
    assert a.config.flow_steps == CFG.student_steps and a.success_scorer is None
    for (name, x), y in zip(a.state_dict().items(), b.state_dict().values()):
        assert torch.equal(x, y), name
    with pytest.raises(ValueError, match="other settings"):
        reflow.run_reflow(ReflowConfig(**{**vars(straight), "lr": 1.0}), tmp_path / "cut", False)


def test_bad_settings_are_refused():
    with pytest.raises(ValueError, match="unknown"):
        ReflowConfig.from_dict({"speed": 1})
    with pytest.raises(ValueError, match="student_steps"):
        ReflowConfig.from_dict({"student_steps": 20, "teacher_steps": 20})
