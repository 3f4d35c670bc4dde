"""Tree programs as data: prefix token arrays, plus the seeds' parenthesised text form.

A program is a tuple of primitive names in prefix order, e.g. the text
``(IF-AND Closer See Sp (IF-NOT HitPT Ep Em))`` is the tokens
``("IF-AND", "Closer", "See", "Sp", "IF-NOT", "HitPT", "Ep", "Em")``.
Because every primitive has a fixed arity, the prefix array alone determines the tree,
a subtree is a contiguous slice, and text -> program -> text is exact.
"""

from __future__ import annotations

import operator
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from itertools import compress
from typing import Any

from ._errors import ProgramSyntaxError

__all__ = [
    "MAX_PROGRAM_DEPTH",
    "MAX_PROGRAM_TOKENS",
    "REACHING",
    "PrimitiveSet",
    "Program",
]

MAX_PROGRAM_TOKENS = 1024
"""Largest program accepted anywhere (tokens); the wire refuses bigger ones."""
MAX_PROGRAM_DEPTH = 17
"""Deepest program accepted anywhere (a lone terminal has depth 1)."""

_TOKEN = re.compile(r"\(|\)|[^\s()]+")


@dataclass(frozen=True)
class PrimitiveSet:
    """The functions (with their arities) and terminals a task's programs are built from."""

    name: str
    """Task name the set belongs to, e.g. ``reaching``."""
    functions: Mapping[str, int]
    """Function name -> number of children (at least 1)."""
    terminals: tuple[str, ...]
    """Terminal names (leaves)."""
    _arity: dict[str, int] = field(init=False, repr=False, compare=False)
    _shallow: int = field(init=False, repr=False, compare=False)
    """Programs of at most this many tokens cannot be deeper than the depth limit."""

    def __post_init__(self) -> None:
        arity = {name: 0 for name in self.terminals}
        arity.update(self.functions)
        object.__setattr__(self, "_arity", arity)
        # One level deeper than the limit takes a chain of MAX_PROGRAM_DEPTH functions, each
        # with its other children leaves: MAX_PROGRAM_DEPTH * (least arity) + 1 tokens.
        least = min(self.functions.values(), default=MAX_PROGRAM_TOKENS)
        object.__setattr__(self, "_shallow", MAX_PROGRAM_DEPTH * least)

    def arity(self, name: str) -> int:
        """Arity of ``name``; KeyError if it is not a primitive of this set."""
        return self._arity[name]

    def __contains__(self, name: object) -> bool:
        return name in self._arity

    def _unknown(self, name: str) -> str:
        known = ", ".join([*self.functions, *self.terminals])
        return f"unknown primitive {name!r} for task {self.name!r} (known: {known})"


REACHING = PrimitiveSet(
    name="reaching",
    functions={"IF": 3, "IF-AND": 4, "IF-OR": 4, "IF-NOT": 3},
    terminals=(
        "Sp", "Sm", "Ep", "Em", "Wp", "Wm",
        "Closer", "Farther", "HitPT", "HitNT", "OnTarget", "See",
    ),
)
"""Seed 000, Tables 1 and 2: the visual-reaching primitives."""


@dataclass(frozen=True)
class Program:
    """A validated tree program in prefix order."""

    tokens: tuple[str, ...]
    """Primitive names in prefix order."""
    pset: PrimitiveSet = field(default=REACHING, compare=False, repr=False)
    """The primitive set the tokens belong to."""

    @classmethod
    def from_tokens(cls, tokens: Sequence[object], pset: PrimitiveSet = REACHING) -> Program:
        """Validate a token array (from the wire or an operator) into a program."""
        # One pass with the arity table at hand; anything unusual goes to the checked pass,
        # which also says what is wrong and where.
        if not isinstance(tokens, (list, tuple)) or not 0 < len(tokens) <= MAX_PROGRAM_TOKENS:
            return cls._checked(tokens, pset)
        arity = pset._arity
        slots = 1
        if len(tokens) <= pset._shallow:  # too short to break the depth limit: arities only
            for token in tokens:
                children = arity.get(token) if type(token) is str else None
                if children is None or not slots:
                    return cls._checked(tokens, pset)
                slots += children - 1
            return cls(tuple(tokens), pset) if not slots else cls._checked(tokens, pset)
        open_children: list[int] = []
        for token in tokens:
            children = arity.get(token) if type(token) is str else None
            if children is None or not slots or len(open_children) >= MAX_PROGRAM_DEPTH:
                return cls._checked(tokens, pset)
            if children:
                slots += children - 1
                open_children.append(children)
                continue
            slots -= 1
            while open_children:
                open_children[-1] -= 1
                if open_children[-1]:
                    break
                open_children.pop()
        return cls(tuple(tokens), pset) if not slots else cls._checked(tokens, pset)

    @classmethod
    def _checked(cls, tokens: Sequence[object], pset: PrimitiveSet) -> Program:
        """Validation token by token, raising at the first fault with its index."""
        if not isinstance(tokens, (list, tuple)) or not tokens:
            raise ProgramSyntaxError("a program is a non-empty array of primitive names", 0)
        if len(tokens) > MAX_PROGRAM_TOKENS:
            raise ProgramSyntaxError(
                f"program has {len(tokens)} tokens, more than the limit {MAX_PROGRAM_TOKENS}",
                MAX_PROGRAM_TOKENS,
            )
        open_slots = 1
        depth_stack: list[int] = []
        for index, token in enumerate(tokens):
            if not isinstance(token, str) or token not in pset:
                shown = token if isinstance(token, str) else type(token).__name__
                raise ProgramSyntaxError(pset._unknown(str(shown)), index)
            if open_slots == 0:
                raise ProgramSyntaxError("tokens left over after a complete program", index)
            open_slots += pset.arity(token) - 1
            if len(depth_stack) + 1 > MAX_PROGRAM_DEPTH:
                raise ProgramSyntaxError(
                    f"program deeper than the limit {MAX_PROGRAM_DEPTH}", index
                )
            _descend(depth_stack, pset.arity(token))
        if open_slots != 0:
            raise ProgramSyntaxError(
                f"program is incomplete: {open_slots} more argument(s) expected", len(tokens)
            )
        return cls(tuple(tokens), pset)  # str subclasses as tokens end up here

    @classmethod
    def from_text(cls, text: str, pset: PrimitiveSet = REACHING) -> Program:
        """Parse the seeds' text form; errors give the character position of the problem."""
        if not isinstance(text, str):
            raise ProgramSyntaxError("program text must be a string", 0)
        # The parser enforces arities and both limits, so its tokens need no second pass.
        return cls(tuple(_parse(text, pset)), pset)

    def to_text(self) -> str:
        """The canonical text form, e.g. ``(IF-NOT HitPT Ep Em)``."""
        arities = self.pset._arity
        out: list[str] = []
        stack: list[int] = []
        for token in self.tokens:
            arity = arities[token]
            if stack:
                out.append(" ")
            out.append(f"({token}" if arity else token)
            if arity:
                stack.append(arity)
                continue
            while stack:
                stack[-1] -= 1
                if stack[-1]:
                    break
                stack.pop()
                out.append(")")
        return "".join(out)

    def __str__(self) -> str:
        return self.to_text()

    def __len__(self) -> int:
        return len(self.tokens)

    @property
    def depth(self) -> int:
        """Depth of the tree; a lone terminal has depth 1."""
        return max(self.node_depths)

    def depths(self) -> list[int]:
        """Depth of every token (root = 1), in prefix order."""
        return list(self.node_depths)

    @property
    def node_depths(self) -> tuple[int, ...]:
        """Depth of every token (root = 1), in prefix order; computed once per program."""
        return self._derived().get("node_depths") or self._keep("node_depths",
                                                                self._node_depths())

    @property
    def function_nodes(self) -> tuple[int, ...]:
        """Indices of the function (internal) nodes, in prefix order; computed once."""
        return self._derived().get("function_nodes") or self._keep("function_nodes",
                                                                   self._nodes(True))

    @property
    def leaf_nodes(self) -> tuple[int, ...]:
        """Indices of the terminals (leaves), in prefix order; computed once."""
        return self._derived().get("leaf_nodes") or self._keep("leaf_nodes", self._nodes(False))

    def _derived(self) -> dict[str, tuple[int, ...]]:
        # A program never changes, so what is derived from its tokens is kept beside them
        # (outside the dataclass fields: equality and hashing stay those of the tokens).
        derived: dict[str, tuple[int, ...]] = self.__dict__.setdefault("_tables", {})
        return derived

    def _keep(self, name: str, value: tuple[int, ...]) -> tuple[int, ...]:
        self._derived()[name] = value
        return value

    def _node_depths(self) -> tuple[int, ...]:
        result: list[int] = []
        open_children: list[int] = []
        for arity in map(self.pset._arity.__getitem__, self.tokens):
            result.append(len(open_children) + 1)
            _descend(open_children, arity)
        return tuple(result)

    def _nodes(self, internal: bool) -> tuple[int, ...]:
        arities = map(self.pset._arity.__getitem__, self.tokens)
        return tuple(compress(range(len(self.tokens)),
                              arities if internal else map(operator.not_, arities)))

    def subtree_end(self, start: int) -> int:
        """Index one past the subtree rooted at ``start``."""
        arities, tokens = self.pset._arity, self.tokens
        open_slots = 1
        index = start
        while open_slots:
            open_slots += arities[tokens[index]] - 1
            index += 1
        return index

    def splice(self, start: int, donor: Program, donor_start: int = 0) -> Program:
        """A new program with the subtree at ``start`` replaced by ``donor``'s subtree at
        ``donor_start``. A whole subtree of a valid program in place of a whole subtree is a
        valid program, so the child is not validated again, and its depth table is made from
        the two parents' instead of a pass over its tokens. The size and depth limits of the
        wire are the caller's to check (``len``, ``depth``)."""
        if donor.pset is not self.pset and donor.pset != self.pset:
            raise ValueError(f"cannot splice a {donor.pset.name!r} subtree into a "
                             f"{self.pset.name!r} program")
        end, donor_end = self.subtree_end(start), donor.subtree_end(donor_start)
        child = Program(self.tokens[:start] + donor.tokens[donor_start:donor_end]
                        + self.tokens[end:], self.pset)
        depths, moved = self.node_depths, donor.node_depths[donor_start:donor_end]
        shift = depths[start] - moved[0]
        if shift:
            moved = tuple(depth + shift for depth in moved)
        child._keep("node_depths", depths[:start] + moved + depths[end:])
        return child

    def replace_subtree(self, start: int, subtree: Iterable[str]) -> Program:
        """A new program with the subtree at ``start`` replaced (validated)."""
        end = self.subtree_end(start)
        tokens = (*self.tokens[:start], *subtree, *self.tokens[end:])
        return Program.from_tokens(tokens, self.pset)


def _descend(stack: list[int], arity: int) -> None:
    """Advance the open-children stack past one token of ``arity``."""
    if arity:
        stack.append(arity)
        return
    while stack:
        stack[-1] -= 1
        if stack[-1]:
            return
        stack.pop()


def _parse(text: str, pset: PrimitiveSet) -> list[str]:
    """The prefix tokens of the text form, in one pass with an explicit stack of open
    functions; a fault raises with the character offset of the word where it was found."""
    words = _TOKEN.findall(text)
    if not words:
        raise ProgramSyntaxError("empty program text", 0)
    arities = pset._arity
    count = len(words)
    tokens: list[str] = []
    open_functions: list[list[Any]] = []  # [name, arity, children still to parse]
    index = 0
    while True:
        # A node is expected at depth len(open_functions) + 1.
        if len(open_functions) >= MAX_PROGRAM_DEPTH:
            raise _fault(text, index, f"program deeper than the limit {MAX_PROGRAM_DEPTH}")
        if len(tokens) >= MAX_PROGRAM_TOKENS:
            raise _fault(text, index,
                         f"program longer than the limit {MAX_PROGRAM_TOKENS} tokens")
        if index >= count:
            raise _fault(text, index, "text ends where a primitive or '(' was expected")
        word = words[index]
        index += 1
        if word == "(":
            index = _open(text, words, index, pset, tokens, open_functions)
            continue
        if word == ")":
            raise _fault(text, index - 1, "unexpected ')'")
        arity = arities.get(word)
        if arity is None:
            raise _fault(text, index - 1, pset._unknown(word))
        if arity:
            raise _fault(text, index - 1, f"function {word!r} must be written as ({word} ...)")
        tokens.append(word)
        index = _close(text, words, index, open_functions)
        if not open_functions:
            break
    if index < count:
        raise _fault(text, index, "text left over after a complete program")
    return tokens


def _open(text: str, words: list[str], index: int, pset: PrimitiveSet, tokens: list[str],
          open_functions: list[list[Any]]) -> int:
    """After a '(' at ``index - 1``: the function name; returns the index after it."""
    if index >= len(words):
        raise _fault(text, index, "text ends where a function name was expected")
    name = words[index]
    if name in ("(", ")"):
        raise _fault(text, index, f"expected a function name, found {name!r}")
    arity = pset._arity.get(name)
    if arity is None:
        raise _fault(text, index, pset._unknown(name))
    if not arity:
        raise _fault(text, index, f"{name!r} is a terminal and takes no arguments; "
                                  "write it without parentheses")
    tokens.append(name)
    index += 1
    _expect_argument(text, words, index, name, arity)
    open_functions.append([name, arity, arity])
    return index


def _close(text: str, words: list[str], index: int, open_functions: list[list[Any]]) -> int:
    """A node just ended: count it in its parent and close every function it completes."""
    while open_functions:
        frame = open_functions[-1]
        frame[2] -= 1
        if frame[2]:
            _expect_argument(text, words, index, frame[0], frame[1])
            return index
        name, arity = frame[0], frame[1]
        if index >= len(words):
            raise _fault(text, index, f"text ends where ')' closing {name} was expected")
        if words[index] != ")":
            raise _fault(text, index, f"{name} takes {arity} arguments, found more; "
                                      "expected ')'")
        index += 1
        open_functions.pop()
    return index


def _expect_argument(text: str, words: list[str], index: int, name: str, arity: int) -> None:
    if index < len(words) and words[index] == ")":
        raise _fault(text, index, f"{name} takes {arity} arguments, found fewer")


def _fault(text: str, index: int, reason: str) -> ProgramSyntaxError:
    """The error for the word at ``index`` (the end of the text past the last word)."""
    starts = [match.start() for match in _TOKEN.finditer(text)]
    return ProgramSyntaxError(reason, starts[index] if index < len(starts) else len(text))
