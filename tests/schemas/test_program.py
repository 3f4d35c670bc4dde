"""Program tokens and text: exact round trips; bad input refused with the position of the fault."""

from __future__ import annotations

import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from schemas import (
    MAX_PROGRAM_DEPTH,
    MAX_PROGRAM_TOKENS,
    REACHING,
    PrimitiveSet,
    Program,
    ProgramSyntaxError,
    SchemaError,
)

FUNCTIONS = tuple(REACHING.functions)
TERMINALS = REACHING.terminals


def grow(rng: np.random.Generator, max_depth: int, p_terminal: float = 0.3) -> list[str]:
    """A random valid program in prefix order (the grow method, depth at most ``max_depth``)."""
    if max_depth == 1 or rng.random() < p_terminal:
        return [str(rng.choice(TERMINALS))]
    name = str(rng.choice(FUNCTIONS))
    tokens = [name]
    for _ in range(REACHING.arity(name)):
        tokens += grow(rng, max_depth - 1, p_terminal)
    return tokens


def random_program(rng: np.random.Generator, max_depth: int) -> list[str]:
    """A grown program that fits the wire's size limit."""
    while True:
        tokens = grow(rng, max_depth)
        if len(tokens) <= MAX_PROGRAM_TOKENS:
            return tokens


def chain(depth: int) -> list[str]:
    """IFs nested through their first child: the thinnest program of ``depth``."""
    return ["IF"] * (depth - 1) + ["Sp"] + ["Sm", "Ep"] * (depth - 1)


def bushy(function: str, internal: int) -> list[str]:
    """A shallow program with ``internal`` function nodes laid out breadth first."""
    arity = REACHING.arity(function)

    def emit(node: int) -> list[str]:
        if node >= internal:
            return ["Wp"]
        out = [function]
        for child in range(arity * node + 1, arity * node + arity + 1):
            out += emit(child)
        return out

    return emit(0)


def node_offsets(text: str) -> list[int]:
    """Character offset where each node of a canonical text starts, in prefix order."""
    offsets = []
    for match in re.finditer(r"[^\s()]+", text):
        start = match.start()
        offsets.append(start - 1 if start and text[start - 1] == "(" else start)
    return offsets


def _tree(children: st.SearchStrategy[list[str]]) -> st.SearchStrategy[list[str]]:
    def node(name: str) -> st.SearchStrategy[list[str]]:
        parts = [children] * REACHING.arity(name)
        return st.tuples(*parts).map(lambda kids: [name] + [t for kid in kids for t in kid])

    return st.one_of(*(node(name) for name in FUNCTIONS))


PROGRAMS = st.recursive(st.sampled_from(TERMINALS).map(lambda t: [t]), _tree, max_leaves=40)


# --- round trips -------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(2))
def test_seeded_random_programs_round_trip_exactly(seed: int) -> None:
    rng = np.random.default_rng(seed)
    for _ in range(200):
        tokens = random_program(rng, int(rng.integers(1, 8)))
        program = Program.from_tokens(tokens)
        text = program.to_text()
        again = Program.from_text(text)
        assert again.tokens == tuple(tokens)
        assert again.to_text() == text
        assert again == program


@settings(max_examples=300, deadline=None)
@given(PROGRAMS)
def test_generated_programs_round_trip_exactly(tokens: list[str]) -> None:
    text = Program.from_tokens(tokens).to_text()
    assert Program.from_text(text).tokens == tuple(tokens)
    assert Program.from_text(text).to_text() == text


@settings(max_examples=200, deadline=None)
@given(PROGRAMS, st.lists(st.sampled_from([" ", "  ", "\n", "\t", " \r\n "]), min_size=1))
def test_any_whitespace_parses_to_the_canonical_program(tokens: list[str],
                                                        spaces: list[str]) -> None:
    canonical = Program.from_tokens(tokens).to_text()
    pieces = re.findall(r"\(|\)|[^\s()]+", canonical)
    messy = "".join(piece + spaces[i % len(spaces)] for i, piece in enumerate(pieces))
    assert Program.from_text(messy).to_text() == canonical


def test_text_form_of_the_seed_example() -> None:
    text = "(IF-AND Closer See Sp (IF-NOT HitPT Ep Em))"
    program = Program.from_text(text)
    assert program.tokens == ("IF-AND", "Closer", "See", "Sp", "IF-NOT", "HitPT", "Ep", "Em")
    assert program.to_text() == text
    assert str(program) == text
    assert len(program) == 8
    assert program.depth == 3


def test_a_lone_terminal_is_a_program() -> None:
    for name in TERMINALS:
        program = Program.from_text(name)
        assert program.tokens == (name,)
        assert program.to_text() == name
        assert program.depth == 1


@pytest.mark.parametrize("seed", range(2))
def test_every_subtree_is_a_contiguous_valid_program(seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    for _ in range(30):
        program = Program.from_tokens(random_program(rng, 5))
        depths = program.depths()
        assert program.depth == max(depths)
        for start in range(len(program)):
            end = program.subtree_end(start)
            sub = Program.from_tokens(program.tokens[start:end])
            assert sub.to_text() in program.to_text()
            assert sub.depth == max(depths[start:end]) - depths[start] + 1


def test_replace_subtree_builds_a_validated_program() -> None:
    program = Program.from_text("(IF Closer (IF See Sp Sm) Ep)")
    replaced = program.replace_subtree(2, ["Wm"])
    assert replaced.to_text() == "(IF Closer Wm Ep)"
    assert program.to_text() == "(IF Closer (IF See Sp Sm) Ep)"
    with pytest.raises(ProgramSyntaxError):
        program.replace_subtree(2, ["IF", "Sp"])


def test_limits_are_accepted_exactly_at_the_limit() -> None:
    deepest = Program.from_tokens(chain(MAX_PROGRAM_DEPTH))
    assert deepest.depth == MAX_PROGRAM_DEPTH
    assert Program.from_text(deepest.to_text()) == deepest
    largest = Program.from_tokens(bushy("IF", (MAX_PROGRAM_TOKENS - 1) // 3))
    assert len(largest) == MAX_PROGRAM_TOKENS
    assert Program.from_text(largest.to_text()) == largest


# --- bad text ----------------------------------------------------------------------------------


BAD_TEXT = [
    # (case, text, expected position, words expected in the reason)
    ("unknown terminal", "(IF Closer Sp Jump)", 14, "unknown primitive 'Jump'"),
    ("unknown root", "Jump", 0, "unknown primitive"),
    ("unknown function", "(JUMP Sp Sm Ep)", 1, "unknown primitive 'JUMP'"),
    ("wrong case", "(if Closer Sp Sm)", 1, "unknown primitive 'if'"),
    ("function without parentheses", "(IF IF Sp Sm)", 4, "(IF ...)"),
    ("function alone", "IF-NOT", 0, "(IF-NOT ...)"),
    ("missing argument", "(IF Closer Sp)", 13, "found fewer"),
    ("no arguments", "(IF-AND)", 7, "found fewer"),
    ("missing nested argument", "(IF Closer (IF-OR See Sp Sm) Ep)", 27, "found fewer"),
    ("extra argument", "(IF Closer Sp Sm Ep)", 17, "found more"),
    ("extra nested argument", "(IF Closer (IF See Sp Sm Wp) Ep)", 25, "found more"),
    ("stray ')' first", ")", 0, "unexpected ')'"),
    ("stray ')' as argument", "(IF Closer ) Sp Sm)", 11, "found fewer"),
    ("stray ')' after program", "Sp )", 3, "left over"),
    ("stray ')' after tree", "(IF Closer Sp Sm))", 17, "left over"),
    ("terminal in parentheses", "(Sp)", 1, "terminal"),
    ("nested terminal in parentheses", "(IF (Closer) Sp Sm)", 5, "terminal"),
    ("parenthesis for a name", "((IF Closer Sp Sm) Sp Sm)", 1, "function name"),
    ("empty parentheses", "()", 1, "function name"),
    ("unterminated", "(IF Closer Sp Sm", 16, "')' closing IF"),
    ("unterminated argument", "(IF Closer Sp", 13, "text ends"),
    ("lone parenthesis", "(", 1, "text ends"),
    ("trailing terminal", "(IF Closer Sp Sm) Ep", 18, "left over"),
    ("two terminals", "Sp Sm", 3, "left over"),
    ("trailing tree", "Sp (IF Closer Sp Sm)", 3, "left over"),
    ("empty", "", 0, "empty"),
    ("only whitespace", "  \n\t ", 0, "empty"),
]


@pytest.mark.parametrize(("case", "text", "position", "reason"), BAD_TEXT,
                         ids=[case[0] for case in BAD_TEXT])
def test_bad_text_is_refused_at_the_problem(case: str, text: str, position: int,
                                            reason: str) -> None:
    with pytest.raises(ProgramSyntaxError) as caught:
        Program.from_text(text)
    assert caught.value.position == position, case
    assert reason in caught.value.reason
    assert f"position {position}" in str(caught.value)
    assert isinstance(caught.value, SchemaError)


def test_too_deep_text_is_refused_at_the_first_node_past_the_limit() -> None:
    text = Program.from_tokens(chain(MAX_PROGRAM_DEPTH)).to_text()
    deeper = text.replace("Sp", "(IF Sp Sm Ep)", 1)
    with pytest.raises(ProgramSyntaxError) as caught:
        Program.from_text(deeper)
    assert "deeper" in caught.value.reason
    assert caught.value.position == deeper.index("Sp")
    assert caught.value.position == len("(IF ") * MAX_PROGRAM_DEPTH


def test_too_long_text_is_refused_at_the_first_node_past_the_limit() -> None:
    tokens = bushy("IF", (MAX_PROGRAM_TOKENS - 1) // 3 + 1)
    assert len(tokens) > MAX_PROGRAM_TOKENS
    canonical = _text_of(tokens)
    with pytest.raises(ProgramSyntaxError) as caught:
        Program.from_text(canonical)
    assert "longer than the limit" in caught.value.reason
    assert caught.value.position == node_offsets(canonical)[MAX_PROGRAM_TOKENS]


def _text_of(tokens: list[str]) -> str:
    """Canonical text of tokens that may exceed the limits (bypasses validation)."""
    return Program(tuple(tokens)).to_text()


def test_non_string_text_is_refused() -> None:
    for value in (None, 5, ["Sp"], b"Sp"):
        with pytest.raises(ProgramSyntaxError) as caught:
            Program.from_text(value)  # type: ignore[arg-type]
        assert caught.value.position == 0


@settings(max_examples=300, deadline=None)
@given(st.lists(st.sampled_from(["(", ")", " ", "Sp", "IF", "IF-AND", "See", "x", "\n"]),
                max_size=40).map("".join))
def test_arbitrary_text_parses_or_is_refused_within_the_text(text: str) -> None:
    try:
        program = Program.from_text(text)
    except ProgramSyntaxError as exc:
        assert 0 <= exc.position <= len(text)
    else:
        assert Program.from_text(program.to_text()) == program


# --- bad token arrays --------------------------------------------------------------------------


BAD_TOKENS = [
    ("not an array", "Sp", 0, "non-empty array"),
    ("a map", {"IF": 3}, 0, "non-empty array"),
    ("nothing", None, 0, "non-empty array"),
    ("a number", 5, 0, "non-empty array"),
    ("empty", [], 0, "non-empty array"),
    ("number token", ["IF", "Closer", 3, "Sm"], 2, "unknown primitive 'int'"),
    ("nil token", ["IF", None, "Sp", "Sm"], 1, "unknown primitive 'NoneType'"),
    ("bytes token", [b"Sp"], 0, "unknown primitive 'bytes'"),
    ("array token", [["Sp"]], 0, "unknown primitive 'list'"),
    ("bool token", ["IF", True, "Sp", "Sm"], 1, "unknown primitive 'bool'"),
    ("unknown name", ["IF", "Closer", "Jump", "Sm"], 2, "unknown primitive 'Jump'"),
    ("parenthesis token", ["(", "Sp"], 0, "unknown primitive '('"),
    ("left over", ["Sp", "Sm"], 1, "left over"),
    ("left over after tree", ["IF", "Closer", "Sp", "Sm", "Ep"], 4, "left over"),
    ("incomplete", ["IF", "Closer", "Sp"], 3, "1 more argument"),
    ("incomplete nested", ["IF-AND", "IF", "See"], 3, "5 more argument"),
    ("function alone", ["IF-NOT"], 1, "3 more argument"),
]


@pytest.mark.parametrize(("case", "tokens", "position", "reason"), BAD_TOKENS,
                         ids=[case[0] for case in BAD_TOKENS])
def test_bad_token_arrays_are_refused_at_the_index(case: str, tokens: object, position: int,
                                                   reason: str) -> None:
    with pytest.raises(ProgramSyntaxError) as caught:
        Program.from_tokens(tokens)  # type: ignore[arg-type]
    assert caught.value.position == position, case
    assert reason in caught.value.reason


def test_too_deep_tokens_are_refused_at_the_first_token_past_the_limit() -> None:
    with pytest.raises(ProgramSyntaxError) as caught:
        Program.from_tokens(chain(MAX_PROGRAM_DEPTH + 1))
    assert "deeper" in caught.value.reason
    assert caught.value.position == MAX_PROGRAM_DEPTH


def test_too_many_tokens_are_refused() -> None:
    tokens = bushy("IF", (MAX_PROGRAM_TOKENS - 1) // 3 + 1)
    with pytest.raises(ProgramSyntaxError) as caught:
        Program.from_tokens(tokens)
    assert str(MAX_PROGRAM_TOKENS) in caught.value.reason
    assert caught.value.position == MAX_PROGRAM_TOKENS
    with pytest.raises(ProgramSyntaxError):
        Program.from_tokens(["Sp"] * (MAX_PROGRAM_TOKENS + 1))


@settings(max_examples=300, deadline=None)
@given(st.lists(st.sampled_from([*FUNCTIONS, *TERMINALS, "Jump", 0, None]), max_size=20))
def test_arbitrary_token_arrays_validate_or_are_refused_within_the_array(
        tokens: list[object]) -> None:
    try:
        program = Program.from_tokens(tokens)
    except ProgramSyntaxError as exc:
        assert 0 <= exc.position <= len(tokens)
    else:
        assert program.tokens == tuple(tokens)
        assert Program.from_text(program.to_text()) == program


# --- derived tables --------------------------------------------------------------------------


def test_depth_and_node_tables_match_the_tree_and_leave_equality_alone() -> None:
    program = Program.from_text("(IF-AND Closer See Sp (IF-NOT HitPT Ep Em))")
    assert program.node_depths == (1, 2, 2, 2, 2, 3, 3, 3)
    assert program.depths() == list(program.node_depths)
    assert program.function_nodes == (0, 4)
    assert program.leaf_nodes == (1, 2, 3, 5, 6, 7)
    twin = Program(program.tokens)
    assert twin == program and hash(twin) == hash(program)


def test_the_depth_limit_holds_for_short_programs_of_unary_functions() -> None:
    unary = PrimitiveSet("unary", {"N": 1, "B": 2}, ("x",))
    deepest = ["N"] * (MAX_PROGRAM_DEPTH - 1) + ["x"]
    assert Program.from_tokens(deepest, unary).depth == MAX_PROGRAM_DEPTH
    with pytest.raises(ProgramSyntaxError) as caught:
        Program.from_tokens(["N", *deepest], unary)
    assert caught.value.position == MAX_PROGRAM_DEPTH
    assert "deeper" in caught.value.reason


def test_a_spliced_child_is_the_replaced_tree_with_its_own_depth_table() -> None:
    rng = np.random.default_rng(8)
    programs = [Program.from_text(text) for text in (
        "(IF-AND Closer See Sp (IF-NOT HitPT Ep Em))", "(IF See (IF-OR HitPT HitNT Sp Sm) Wm)",
        "Sp", "(IF-NOT (IF Closer Sp (IF See Ep Em)) Wp Wm)")]
    for _ in range(300):
        receiver, donor = (programs[int(i)] for i in rng.integers(len(programs), size=2))
        start, donor_start = int(rng.integers(len(receiver))), int(rng.integers(len(donor)))
        child = receiver.splice(start, donor, donor_start)
        subtree = donor.tokens[donor_start:donor.subtree_end(donor_start)]
        assert child == receiver.replace_subtree(start, subtree)
        assert child.node_depths == Program(child.tokens).node_depths
        if len(child) < 60:  # children become receivers and donors too
            programs.append(child)


def test_a_subtree_of_another_primitive_set_is_refused() -> None:
    other = PrimitiveSet("other", {"N": 1}, ("x",))
    with pytest.raises(ValueError, match="cannot splice"):
        Program.from_text("(IF Sp Sm Ep)").splice(1, Program.from_tokens(["x"], other))
