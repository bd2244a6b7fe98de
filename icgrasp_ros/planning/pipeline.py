"""The planner's pipeline: every stage a plan can run, in order, with what turns it off.

``PIPELINE`` is the one list: ``GraspPlanner.stages`` builds a plan's stages from it (those whose
``on(planner)`` holds, by the planner's settings, which default to ``config.PlannerConfig``),
and the README's stage table is generated from it (``python -m icgrasp_ros.planning.pipeline``
rewrites it; a test checks it). ``scene`` runs first in every plan: it makes the state the
others read.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from icgrasp_ros.planning import stages as st

README = Path(__file__).resolve().parents[2] / "README.md"
TABLE_BEGIN, TABLE_END = "<!-- stages:begin -->", "<!-- stages:end -->"
ALWAYS = lambda planner: True


@dataclass(frozen=True)
class StageSpec:
    """One stage: its ``name`` in the trace, the module that implements it, what it does, the
    setting that takes it out of the list ('' if none), whether a planner runs it, and how a
    planner builds it."""

    name: str
    module: str
    does: str
    off: str
    on: Callable[[object], bool]
    build: Callable[[object], st.Stage] | None


def _steer(p) -> st.Stage:
    return st.Steer(p.draw(), p.steering_cache, p.steer_rounds, p.steer_restart_t, p.steer_seeds)


def _score(p) -> st.Stage:
    return st.Score(p.policy, p.store, p.cache, p.centre, p.rank_by_context, p.use_scorer)


def _flow(p) -> st.Stage:
    return st.Flow(p.draw(), p.sample_factor, p.explore_factor, p.steer_factor)


_transfer = lambda p: p.transfer_t > 0
_context = lambda p: p.context_size > 0
_avoid = lambda p: p.avoid_failures > 0

PIPELINE = (
    StageSpec(
        "scene",
        "planner.py",
        "validates the cloud once; adds the support patch the policy sees",
        "",
        ALWAYS,
        None,
    ),
    StageSpec(
        "context",
        "stages/context.py",
        "chooses the successes that steer; explores while only failures are stored",
        "`context_size` 0",
        _context,
        lambda p: st.ChooseContext(
            p.policy,
            p.store,
            p.cache,
            p.centre,
            p.context_size,
            p.selection,
            p.rank_by_context,
            p.active_steering,
        ),
    ),
    StageSpec(
        "encode",
        "stages/encode.py",
        "encodes the cloud once for every later stage",
        "",
        ALWAYS,
        lambda p: st.Encode(p.policy),
    ),
    StageSpec(
        "recall",
        "stages/avoid.py",
        "carries the newest stored failures onto the cloud by registration",
        "`avoid_failures` 0 (the default)",
        _avoid,
        lambda p: st.Recall(p.store, p.avoid_failures),
    ),
    StageSpec(
        "transfer",
        "stages/propose.py",
        "carries the chosen successes onto the cloud (not near a failure); by its fit, "
        "registration or the learned locator steers",
        "`context_transfer` 0",
        _transfer,
        lambda p: st.Transfer(
            p.transfer_t,
            p.failure_radius,
            p.failure_angle,
            p.steer_max_residual,
            p.steer_min_rival,
        ),
    ),
    StageSpec(
        "flow",
        "stages/propose.py",
        "samples the flow; turns grasps off the support plane or drops them, tops up",
        "",
        ALWAYS,
        _flow,
    ),
    StageSpec(
        "steer",
        "stages/propose.py",
        "keeps what the learned comparison with the context ranks best, resamples near it",
        "`learned_steering` false",
        lambda p: p.steering is not None,
        _steer,
    ),
    StageSpec(
        "hold",
        "stages/propose.py",
        "plans a stored success again where the object has not moved",
        "`context_transfer` 0",
        _transfer,
        lambda p: st.Hold(),
    ),
    StageSpec(
        "clear",
        "stages/clear.py",
        "widens or backs off each grasp until it clears the cloud; flags the rest",
        "",
        ALWAYS,
        lambda p: st.Clear(p.refine),
    ),
    StageSpec(
        "score",
        "stages/score.py",
        "success scorer (or consensus and contact), affinity to the context",
        "",
        ALWAYS,
        _score,
    ),
    StageSpec(
        "avoid",
        "stages/avoid.py",
        "lowers the score of grasps within `failure_radius` / `failure_angle` of a stored failure",
        "`avoid_failures` 0 (the default)",
        _avoid,
        lambda p: st.Avoid(p.failure_radius, p.failure_angle),
    ),
    StageSpec(
        "collide",
        "stages/collide.py",
        "drops grasps whose palm, fingers, closing volume or approach corridor strike the rest "
        "of the scene",
        "`scene_collision` false (the default)",
        lambda p: p.scene_collision,
        lambda p: st.Collide(p.approach_corridor, p.scene_clearance),
    ),
    StageSpec("rank", "stages/order.py", "best first", "", ALWAYS, lambda p: st.Rank()),
    StageSpec(
        "spread",
        "stages/order.py",
        "while exploring, halves the score of near copies",
        "`context_size` 0 or `context_ranking` false",
        lambda p: p.context_size > 0 and p.rank_by_context,
        lambda p: st.Spread(),
    ),
    StageSpec(
        "select",
        "stages/order.py",
        "keeps the best `num_grasps`",
        "",
        ALWAYS,
        lambda p: st.Select(),
    ),
    StageSpec(
        "stroke",
        "stages/order.py",
        "drops grasps wider than the gripper opens",
        "no `max_width` (the node always sets it)",
        lambda p: p.max_width is not None,
        lambda p: st.Stroke(p.max_width),
    ),
)


def build(planner) -> list[st.Stage]:
    """The stages after ``scene`` that ``planner`` runs with its current settings, in order."""
    return [spec.build(planner) for spec in PIPELINE if spec.build and spec.on(planner)]


def markdown_table() -> str:
    """The README's stage table: one row per stage of ``PIPELINE`` (the modules are in
    docs/how_it_works.md, one section per stage)."""
    lines = ["| stage | what it does | not in the plan with |", "|---|---|---|"]
    for spec in PIPELINE:
        lines.append(f"| `{spec.name}` | {spec.does} | {spec.off or '-'} |")
    return "\n".join(lines) + "\n"


def readme_table(text: str) -> str:
    """The stage table between the README's markers."""
    return text.split(TABLE_BEGIN, 1)[1].split(TABLE_END, 1)[0].strip("\n") + "\n"


def write_readme() -> None:
    text = README.read_text()
    head, rest = text.split(TABLE_BEGIN, 1)
    tail = rest.split(TABLE_END, 1)[1]
    README.write_text(f"{head}{TABLE_BEGIN}\n{markdown_table()}{TABLE_END}{tail}")


if __name__ == "__main__":
    write_readme()
