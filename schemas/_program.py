"""Tree programs as data: prefix token arrays, plus the seeds' parenthesised text form.

A program is a tuple of primitive names in prefix order, e.g. the text
``(IF-AND Closer See Sp (IF-NOT HitPT Ep Em))`` is the tokens
``("IF-AND", "Closer", "See", "Sp", "IF-NOT", "HitPT", "Ep", "Em")``.
Because every primitive has a fixed arity, the prefix array alone determines the tree,
a subtree is a contiguous slice, and text -> program -> text is exact.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field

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

    def __post_init__(self) -> None:
        arity = {name: 0 for name in self.terminals}
        arity.update(self.functions)
        object.__setattr__(self, "_arity", arity)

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
        if not isinstance(tokens, (list, tuple)) or not tokens:
            raise ProgramSyntaxError("a program is a non-empty array of primitive names", 0)
        if len(tokens) > MAX_PROGRAM_TOKENS:
            raise ProgramSyntaxError(
                f"program has {len(tokens)} tokens, more than the limit {MAX_PROGRAM_TOKENS}",
                MAX_PROGRAM_TOKENS,
            )
        open_slots = 1
        depth_stack: list[int] = []
        max_depth = 0
        for index, token in enumerate(tokens):
            if not isinstance(token, str) or token not in pset:
                shown = token if isinstance(token, str) else type(token).__name__
                raise ProgramSyntaxError(pset._unknown(str(shown)), index)
            if open_slots == 0:
                raise ProgramSyntaxError("tokens left over after a complete program", index)
            open_slots += pset.arity(token) - 1
            depth = len(depth_stack) + 1
            max_depth = max(max_depth, depth)
            if depth > MAX_PROGRAM_DEPTH:
                raise ProgramSyntaxError(
                    f"program deeper than the limit {MAX_PROGRAM_DEPTH}", index
                )
            _descend(depth_stack, pset.arity(token))
        if open_slots != 0:
            raise ProgramSyntaxError(
                f"program is incomplete: {open_slots} more argument(s) expected", len(tokens)
            )
        return cls(tuple(tokens), pset)

    @classmethod
    def from_text(cls, text: str, pset: PrimitiveSet = REACHING) -> Program:
        """Parse the seeds' text form; errors give the character position of the problem."""
        if not isinstance(text, str):
            raise ProgramSyntaxError("program text must be a string", 0)
        parser = _Parser(text, pset)
        tokens = parser.parse()
        return cls.from_tokens(tokens, pset)

    def to_text(self) -> str:
        """The canonical text form, e.g. ``(IF-NOT HitPT Ep Em)``."""
        out: list[str] = []
        stack: list[int] = []
        for token in self.tokens:
            arity = self.pset.arity(token)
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
        return max(self.depths())

    def depths(self) -> list[int]:
        """Depth of every token (root = 1), in prefix order."""
        result: list[int] = []
        stack: list[int] = []
        for token in self.tokens:
            result.append(len(stack) + 1)
            _descend(stack, self.pset.arity(token))
        return result

    def subtree_end(self, start: int) -> int:
        """Index one past the subtree rooted at ``start``."""
        open_slots = 1
        index = start
        while open_slots:
            open_slots += self.pset.arity(self.tokens[index]) - 1
            index += 1
        return index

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


class _Parser:
    """Recursive-descent parser over the text form, remembering character offsets."""

    def __init__(self, text: str, pset: PrimitiveSet) -> None:
        self.matches = [(m.group(), m.start()) for m in _TOKEN.finditer(text)]
        self.text = text
        self.pset = pset
        self.index = 0
        self.tokens: list[str] = []

    def parse(self) -> list[str]:
        if not self.matches:
            raise ProgramSyntaxError("empty program text", 0)
        self._node(depth=1)
        if self.index < len(self.matches):
            raise ProgramSyntaxError("text left over after a complete program", self._pos())
        return self.tokens

    def _pos(self) -> int:
        if self.index < len(self.matches):
            return self.matches[self.index][1]
        return len(self.text)

    def _next(self, expected: str) -> tuple[str, int]:
        if self.index >= len(self.matches):
            raise ProgramSyntaxError(f"text ends where {expected} was expected", len(self.text))
        item = self.matches[self.index]
        self.index += 1
        return item

    def _node(self, depth: int) -> None:
        if depth > MAX_PROGRAM_DEPTH:
            raise ProgramSyntaxError(f"program deeper than the limit {MAX_PROGRAM_DEPTH}",
                                     self._pos())
        if len(self.tokens) >= MAX_PROGRAM_TOKENS:
            raise ProgramSyntaxError(
                f"program longer than the limit {MAX_PROGRAM_TOKENS} tokens", self._pos())
        word, pos = self._next("a primitive or '('")
        if word == ")":
            raise ProgramSyntaxError("unexpected ')'", pos)
        if word != "(":
            self._terminal(word, pos)
            return
        name, name_pos = self._next("a function name")
        if name in ("(", ")") or name not in self.pset:
            raise ProgramSyntaxError(self.pset._unknown(name) if name not in "()" else
                                     f"expected a function name, found {name!r}", name_pos)
        arity = self.pset.arity(name)
        if arity == 0:
            raise ProgramSyntaxError(f"{name!r} is a terminal and takes no arguments; "
                                     "write it without parentheses", name_pos)
        self.tokens.append(name)
        for _ in range(arity):
            if self.index < len(self.matches) and self.matches[self.index][0] == ")":
                raise ProgramSyntaxError(f"{name} takes {arity} arguments, found fewer",
                                         self._pos())
            self._node(depth + 1)
        close, close_pos = self._next(f"')' closing {name}")
        if close != ")":
            raise ProgramSyntaxError(f"{name} takes {arity} arguments, found more; "
                                     "expected ')'", close_pos)

    def _terminal(self, word: str, pos: int) -> None:
        if word not in self.pset:
            raise ProgramSyntaxError(self.pset._unknown(word), pos)
        if self.pset.arity(word):
            raise ProgramSyntaxError(f"function {word!r} must be written as ({word} ...)", pos)
        self.tokens.append(word)
