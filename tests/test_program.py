"""Planner output is parsed with ast and checked against the skill registry; never executed."""

from __future__ import annotations

import pytest

from rovid.instruction import Arrow, Circle, Instruction, Step
from rovid.program import ProgramError, keypoint_variables, parse_program

ARROW = Arrow((100.0, 100.0), ((120.0, 110.0), (140.0, 120.0)), (160.0, 130.0))
ROT = Circle((300.0, 200.0), 30.0, rotation=Arrow((330.0, 200.0), (), (300.0, 170.0)))
INSTRUCTION = Instruction(640, 480, (Step(1, "green", (ARROW,)), Step(2, "blue", (ROT, Circle((50.0, 50.0), 20.0, arm=2)))))
VARS = keypoint_variables(INSTRUCTION)


def test_variables_name_every_keypoint_with_book_aliases() -> None:
    assert {"tail1", "waypoints1", "head1", "starting_point1", "waypoint1", "ending_point1",
            "center2_1", "angle2_1", "center2_2"} == set(VARS)
    assert VARS["center2_2"].arm == 2 and VARS["starting_point1"].part == "tail"


def test_a_valid_program_parses_to_registered_calls() -> None:
    calls = parse_program("grasp(tail1)\nfollow(waypoints1)\nmove_to(head1)\nrelease()\nrotate(center2_1, angle2_1)\nlift(0.1)", VARS)
    assert [c.skill for c in calls] == ["grasp", "follow", "move_to", "release", "rotate", "lift"]
    assert calls[-1].args == (0.1,) and calls[0].line == 1


def test_rovi_book_answers_map_onto_the_registry() -> None:
    code = "grasp(starting_point1)\nmove(starting_point1, waypoint1, ending_point1)\nRelease_gripper()"
    assert [str(c) for c in parse_program(code, VARS)] == [
        "grasp(starting_point1)", "follow(waypoint1)", "move_to(ending_point1)", "release()"]
    assert [c.skill for c in parse_program("pick(center2_2)", VARS)] == ["grasp", "lift"]


@pytest.mark.parametrize("code, message", [
    ("import os", r"line 1: `import os`: only skill calls are allowed, not import statements"),
    ("__import__('os').system('rm -rf /')", r"only plain skill names may be called"),
    ("os.system('ls')", r"only plain skill names may be called"),
    ("for i in range(3):\n    grasp(tail1)", r"line 1: `for i in range\(3\):`: only skill calls are allowed, not for statements"),
    ("x = 1", r"not assign statements"),
    ("grasp(tail9)", r"'tail9' is not a keypoint of this sketch"),
    ("explode(tail1)", r"'explode' is not a skill; skills are follow, grasp"),
    ("grasp(tail1, head1)", r"grasp takes 1 argument\(s\) \(target\), got 2"),
    ("grasp(target=tail1)", r"keyword arguments are not accepted"),
    ("lift(head1)", r"lift's 'height' must be a number, got keypoint 'head1'"),
    ("rotate(center2_1, 1e9)", r"the number 1e\+09 is out of range"),
    ("grasp(eval('tail1'))", r"arguments must be keypoint names, lists of them or numbers, not Call"),
    ("grasp(tail1", r"line 1: `grasp\(tail1`: not valid call syntax"),
    ("lambda: grasp(tail1)", r"only skill calls are allowed"),
    ("", r"the program has no skill calls"),
])
def test_hostile_and_malformed_programs_are_rejected_quoting_the_line(code: str, message: str) -> None:
    with pytest.raises(ProgramError, match=message):
        parse_program(code, VARS)


def test_calls_mixing_arms_are_rejected() -> None:
    both = Instruction(640, 480, (Step(1, "green", (Arrow((1.0, 1.0), (), (9.0, 9.0), arm=1), Circle((50.0, 50.0), 20.0, arm=2))),))
    with pytest.raises(ProgramError, match=r"one call uses keypoints of arms \[1, 2\]"):
        parse_program("follow([tail1_1, center1_2])", keypoint_variables(both))


def test_long_programs_are_refused() -> None:
    with pytest.raises(ProgramError, match="at most 64"):
        parse_program("release()\n" * 65, VARS)
