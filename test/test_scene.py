"""Problem files: round trip, and a clear error naming id and field for each broken record
while the other records are still read."""

from __future__ import annotations

import json

import pytest

from pls_planner.errors import ProblemError
from pls_planner.scene import Obstacle, OtherArm, Problem, Scene, load_problems, parse_problem, write_problems

GOOD = {"id": "p1",
        "scene": {"obstacles": [{"type": "box", "size": [0.2, 0.3, 0.4], "pose": [0.5, 0, 0.2, 0, 0, 0, 1]},
                                {"type": "sphere", "radius": 0.1, "pose": [0.5, 0.5, 0.5, 0, 0, 0, 1]},
                                {"type": "cylinder", "radius": 0.05, "length": 0.5, "pose": [0, 0.6, 0.25, 0, 0, 0, 1]},
                                {"type": "capsule", "radius": 0.05, "length": 0.3, "pose": [0, -0.6, 0.25, 0, 0, 0, 1]}],
                  "other_arms": [{"base_pose": [1.5, 0, 0, 0, 0, 1, 0], "q": [0, -1.57, 0, -1.57, 0, 0]}]},
        "start": [0, -1.57, 1.57, -1.57, -1.57, 0], "goal": [1, -1.2, 1.2, -1.57, -1.57, 0],
        "unknown_key": "ignored"}


def test_round_trip(tmp_path):
    prob = parse_problem(GOOD)
    assert prob.scene.obstacles[2] == Obstacle("cylinder", (0, 0.6, 0.25, 0, 0, 0, 1), radius=0.05, length=0.5)
    assert prob.scene.other_arms[0] == OtherArm((1.5, 0, 0, 0, 0, 1, 0), (0, -1.57, 0, -1.57, 0, 0))
    path = tmp_path / "p.jsonl"
    write_problems(path, [prob, Problem("p2", Scene(), prob.start, prob.goal)])
    back, errors = load_problems(path)
    assert errors == [] and back[0] == prob and back[1].scene == Scene()


@pytest.mark.parametrize("mutate,field,words", [
    (lambda d: d.update(start=[0.0] * 5), "start", "expected 6 numbers"),
    (lambda d: d.update(goal=[0, 0, float("nan"), 0, 0, 0]), "goal", "finite"),
    (lambda d: d.update(goal=[0, 0, 7.0, 0, 0, 0]), "goal[2]", "joint limits"),
    (lambda d: d["scene"]["obstacles"].append({"type": "torus", "radius": 1}), "scene.obstacles[4].type", "unknown obstacle type"),
    (lambda d: d["scene"]["obstacles"][0].update(size=[0.1, -1, 0.1]), "scene.obstacles[0].size", "positive"),
    (lambda d: d["scene"]["obstacles"][1].update(pose=[0, 0, 0, 0, 0, 0, 0]), "scene.obstacles[1].pose", "zero norm"),
    (lambda d: d["scene"]["other_arms"][0].update(q=[0, 0]), "scene.other_arms[0].q", "expected 6"),
    (lambda d: d.pop("goal"), "goal", "missing"),
])
def test_broken_fields_are_named(mutate, field, words):
    d = json.loads(json.dumps(GOOD))
    mutate(d)
    with pytest.raises(ProblemError) as info:
        parse_problem(d)
    assert info.value.problem_id == "p1" and info.value.field == field
    assert words in str(info.value) and "'p1'" in str(info.value)


def test_bad_lines_do_not_stop_the_file(tmp_path):
    path = tmp_path / "mixed.jsonl"
    bad = dict(GOOD, id="bad", start=[0.0] * 3)
    lines = [json.dumps(GOOD), json.dumps(bad), json.dumps(dict(GOOD, id="p3"))[:40], "", json.dumps(dict(GOOD, id="p4"))]
    path.write_text("\n".join(lines) + "\n")
    problems, errors = load_problems(path)
    assert [p.id for p in problems] == ["p1", "p4"]
    assert [(e.line, e.problem_id) for e in errors] == [(2, "bad"), (3, "line 3")]
    assert "not valid JSON" in errors[1].reason and str(path) in str(errors[1])
