"""Skill programs as planners write them, parsed safely and checked against the skill registry.

Planner output (a VLM's code, or the symbolic planner's) is Python-like text, one skill call
per line, e.g. ``grasp(tail1)`` / ``follow(waypoints1)`` / ``move_to(head1)`` / ``release()``.
It is parsed with ``ast`` and never executed: only top-level calls of registered skills (or
of the RoVI Book's names, mapped onto them) with positional arguments that are keypoint
variables of the sketch, lists of them, or numbers. Anything else is rejected with the line.

Keypoint variables of an ``Instruction``: for step k (its only symbol) or symbol j of step k
(suffix ``k_j`` when a step has several): an arrow gives ``tail<s>``, ``waypoints<s>``
(a path), ``head<s>``; a circle gives ``center<s>`` and, with a curved arrow, ``angle<s>``
(radians). The RoVI Book's ``starting_point<s>``, ``waypoint<s>``, ``ending_point<s>`` are
aliases of tail, waypoints and head.
"""

from __future__ import annotations

import ast
import enum
from dataclasses import dataclass
from typing import Any, Union

from rovid.instruction import Arrow, Instruction
from rovid.skills import SKILLS, ArgType, SkillCall, SkillError, check_call

MAX_PROGRAM_LINES = 64
MAX_PROGRAM_CHARS = 8192
MAX_NUMBER = 10.0  # |literal| bound: metres and radians in a program are small


class ProgramError(ValueError):
    """A program line is not an allowed skill call; the message quotes the line."""


class VarKind(enum.Enum):
    KEYPOINT = "keypoint"
    PATH = "path"
    NUMBER = "number"


@dataclass(frozen=True)
class Variable:
    """A name a program may use: what it is, the step and symbol it comes from, the arm."""

    name: str
    kind: VarKind
    step: int
    symbol: int
    part: str  # tail, waypoints, head, center, angle
    arm: int | None


Arg = Union[str, float, tuple[str, ...]]  # a variable name, a number, or a list of names


@dataclass(frozen=True)
class ProgramCall:
    """A validated call: registered skill, arguments as variable names / numbers, source line."""

    skill: str
    args: tuple[Arg, ...]
    line: int
    text: str
    arm: int | None = None

    def __str__(self) -> str:
        def show(a: Arg) -> str:
            return "[" + ", ".join(a) + "]" if isinstance(a, tuple) else (f"{a:g}" if isinstance(a, float) else a)
        return f"{self.skill}({', '.join(show(a) for a in self.args)})"


BOOK_PARTS = {"starting_point": "tail", "waypoint": "waypoints", "ending_point": "head"}  # RoVI Book names


def symbol_suffix(step: int, index: int, count: int) -> str:
    """The variable suffix of symbol ``index`` (1-based) of ``count`` in step ``step``."""
    return f"{step}" if count == 1 else f"{step}_{index}"


def keypoint_variables(instruction: Instruction) -> dict[str, Variable]:
    """Every variable name the sketch defines, aliases included."""
    out: dict[str, Variable] = {}
    for step in instruction.steps:
        for j, sym in enumerate(step.symbols, start=1):
            s = symbol_suffix(step.step, j, len(step.symbols))
            parts = ([("tail", VarKind.KEYPOINT), ("waypoints", VarKind.PATH), ("head", VarKind.KEYPOINT)]
                     if isinstance(sym, Arrow) else
                     [("center", VarKind.KEYPOINT)] + ([("angle", VarKind.NUMBER)] if sym.rotation is not None else []))
            for part, kind in parts:
                out[f"{part}{s}"] = Variable(f"{part}{s}", kind, step.step, j, part, sym.arm)
            if isinstance(sym, Arrow):
                for alias, part in BOOK_PARTS.items():
                    out[f"{alias}{s}"] = out[f"{part}{s}"]
    return out


def program_text(calls: list[ProgramCall]) -> str:
    """The canonical text of a program (what the symbolic planner writes)."""
    return "\n".join(str(c) for c in calls)


# RoVI Book names -> (registered skill, how its arguments map). "move(start, via, end)" is a
# carry along the path to the end; "pick(x)" is a grasp and a lift.
BOOK_ALIASES = {
    "release_gripper": "release", "open_gripper": "release", "move_to_point": "move_to",
    "grasp_object": "grasp", "rotate_object": "rotate", "press_button": "press",
}


def parse_program(code: str, variables: dict[str, Variable]) -> list[ProgramCall]:
    """Parse ``code`` into validated calls; ``ProgramError`` on the first bad line."""
    if len(code) > MAX_PROGRAM_CHARS:
        raise ProgramError(f"the program is {len(code)} characters; at most {MAX_PROGRAM_CHARS} are accepted")
    try:
        tree = ast.parse(code, mode="exec")
    except SyntaxError as e:
        raise ProgramError(f"line {e.lineno}: `{(e.text or '').strip()}`: not valid call syntax ({e.msg})") from None
    except (RecursionError, MemoryError, ValueError) as e:  # absurd nesting, NUL bytes, lone surrogates
        raise ProgramError(f"the program cannot be parsed: {type(e).__name__}") from None
    lines = code.splitlines()
    if len(tree.body) > MAX_PROGRAM_LINES:
        raise ProgramError(f"the program has {len(tree.body)} statements; at most {MAX_PROGRAM_LINES} are accepted")
    calls: list[ProgramCall] = []
    for node in tree.body:
        text = lines[node.lineno - 1].strip() if node.lineno - 1 < len(lines) else ""
        calls.extend(_statement(node, text, variables))
    if not calls:
        raise ProgramError("the program has no skill calls")
    return calls


def _reject(node: ast.AST, text: str, why: str) -> ProgramError:
    return ProgramError(f"line {getattr(node, 'lineno', '?')}: `{text}`: {why}")


def _statement(node: ast.stmt, text: str, variables: dict[str, Variable]) -> list[ProgramCall]:
    if not isinstance(node, ast.Expr) or not isinstance(node.value, ast.Call):
        raise _reject(node, text, f"only skill calls are allowed, not {type(node).__name__.lower()} statements")
    call = node.value
    if not isinstance(call.func, ast.Name):
        raise _reject(node, text, "only plain skill names may be called (no attributes, no expressions)")
    if call.keywords:
        raise _reject(node, text, "keyword arguments are not accepted; pass arguments by position")
    name = call.func.id
    args = tuple(_argument(a, node, text, variables) for a in call.args)
    expanded = _expand_book_call(name, args, node, text)
    return [_checked(skill, a, node, text, variables) for skill, a in expanded]


def _expand_book_call(name: str, args: tuple[Arg, ...], node: ast.AST, text: str) -> list[tuple[str, tuple[Arg, ...]]]:
    key = name.lower()
    if key == "move":
        if len(args) == 3:  # move(start, via, end)
            return [("follow", (args[1],)), ("move_to", (args[2],))]
        if len(args) == 2:  # move(start, end)
            return [("move_to", (args[1],))]
        raise _reject(node, text, f"move() takes (start, waypoints, end) or (start, end), got {len(args)} argument(s)")
    if key in ("pick", "pick_up"):
        return [("grasp", args), ("lift", (0.1,))]
    return [(BOOK_ALIASES.get(key, name), args)]


def _argument(a: ast.expr, node: ast.AST, text: str, variables: dict[str, Variable]) -> Arg:
    if isinstance(a, ast.Name):
        if a.id not in variables:
            known = ", ".join(sorted(variables)) or "none"
            raise _reject(node, text, f"'{a.id}' is not a keypoint of this sketch (keypoints: {known})")
        return a.id
    if isinstance(a, ast.List) and all(isinstance(e, ast.Name) for e in a.elts):
        return tuple(_argument(e, node, text, variables) for e in a.elts)  # type: ignore[misc]
    number = _number(a)
    if number is not None:
        if abs(number) > MAX_NUMBER:
            raise _reject(node, text, f"the number {number:g} is out of range (|x| <= {MAX_NUMBER:g})")
        return number
    raise _reject(node, text, f"arguments must be keypoint names, lists of them or numbers, not {type(a).__name__}")


def _number(a: ast.expr) -> float | None:
    """A numeric literal with any number of leading signs, or None."""
    sign = 1.0
    while isinstance(a, ast.UnaryOp) and isinstance(a.op, (ast.USub, ast.UAdd)):
        sign = -sign if isinstance(a.op, ast.USub) else sign
        a = a.operand
    if isinstance(a, ast.Constant) and isinstance(a.value, (int, float)) and not isinstance(a.value, bool):
        return sign * float(a.value)
    return None


def _kind(arg: Arg, variables: dict[str, Variable]) -> ArgType:
    if isinstance(arg, float):
        return ArgType.NUMBER
    if isinstance(arg, tuple):
        return ArgType.PATH
    return {VarKind.KEYPOINT: ArgType.KEYPOINT, VarKind.PATH: ArgType.PATH, VarKind.NUMBER: ArgType.NUMBER}[variables[arg].kind]


def _checked(skill_name: str, args: tuple[Arg, ...], node: ast.AST, text: str, variables: dict[str, Variable]) -> ProgramCall:
    skill = SKILLS.get(skill_name)
    if skill is None:
        raise _reject(node, text, f"'{skill_name}' is not a skill; skills are {', '.join(sorted(SKILLS))}")
    if len(args) != len(skill.params):
        raise _reject(node, text, f"{skill_name} takes {len(skill.params)} argument(s) "
                                  f"({', '.join(p.name for p in skill.params) or 'none'}), got {len(args)}")
    for param, arg in zip(skill.params, args):
        kind = _kind(arg, variables)
        if kind is not param.type and not (param.type is ArgType.PATH and kind is ArgType.KEYPOINT):
            raise _reject(node, text, f"{skill_name}'s '{param.name}' must be a {param.type.value}, got {kind.value} {arg!r}")
    arms = {variables[n].arm for a in args for n in ((a,) if isinstance(a, str) else a if isinstance(a, tuple) else ())}
    arms.discard(None)
    if len(arms) > 1:
        raise _reject(node, text, f"one call uses keypoints of arms {sorted(arms)}; a call drives one arm")
    return ProgramCall(skill_name, args, getattr(node, "lineno", 0), text, arms.pop() if arms else None)


def bind(calls: list[ProgramCall], values: dict[str, Any]) -> list[SkillCall]:
    """Skill calls with each variable replaced by its 3D value (``Keypoint3D``, a tuple of
    them, or a number), checked once more against the registry."""
    out = []
    for c in calls:
        args = []
        for a in c.args:
            if isinstance(a, float):
                args.append(a)
            elif isinstance(a, tuple):
                args.append(tuple(k for n in a for k in _as_path(values[n])))
            else:
                value = values[a]
                param = SKILLS[c.skill].params[len(args)]
                args.append(tuple(_as_path(value)) if param.type is ArgType.PATH else value)
        call = SkillCall(c.skill, tuple(args))
        try:
            check_call(call)
        except SkillError as e:
            raise ProgramError(f"line {c.line}: `{c.text}`: {e}") from e
        out.append(call)
    return out


def _as_path(value: Any) -> tuple[Any, ...]:
    return tuple(value) if isinstance(value, (list, tuple)) else (value,)
