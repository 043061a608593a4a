"""Tokens of the specification language (see `stljax.language.parser` for the grammar).

The lexer turns a specification string into a list of `Token`s ending with an ``"end"`` token,
drops whitespace, newlines and comments (``#`` or ``%`` to the end of the line), and checks that
parentheses and brackets balance, so that an unmatched one is reported where it stands.

>>> [t.text for t in tokenize("G[0,5](x >= 1)  # comment")]
['G', '[', '0', ',', '5', ']', '(', 'x', '>=', '1', ')', '']
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Literal

from stljax.errors import ParseError

TokenKind = Literal["number", "name", "op", "end"]

# Longest operators first so that "->" is not read as "-" then ">".
_OPERATORS = (
    "->", "&&", "||", ">=", "<=",
    "(", ")", "[", "]", ",", ":", "+", "-", "*", "/", ">", "<", "&", "|", "!",
)
_TOKEN = re.compile(
    r"(?P<space>\s+)"
    r"|(?P<comment>[#%][^\n]*)"
    r"|(?P<number>(?:\d+\.\d*|\.\d+|\d+)(?:[eE][+-]?\d+)?)"
    r"|(?P<name>[A-Za-z_][A-Za-z0-9_]*)"
    r"|(?P<op>" + "|".join(re.escape(op) for op in _OPERATORS) + r")"
)
_CLOSING = {"(": ")", "[": "]"}
_OPENING = {")": "(", "]": "["}


@dataclass(frozen=True)
class Token:
    """One token of a specification.

    Attributes:
        kind: ``"number"``, ``"name"`` (identifiers and keywords), ``"op"`` or ``"end"``.
        text: the characters of the token as written (empty for ``"end"``).
        position: 0-based offset of its first character in the source.
        value: the number's value for ``"number"`` tokens, else None.
    """

    kind: TokenKind
    text: str
    position: int
    value: float | None = None

    def describe(self) -> str:
        """How error messages name this token: ``'&'`` or ``end of input``."""
        return "end of input" if self.kind == "end" else repr(self.text)


def tokenize(source: str) -> list[Token]:
    """Split ``source`` into tokens, ending with one ``"end"`` token.

    Raises:
        ParseError: on a character that starts no token, on a number too large for a float,
            or on unbalanced parentheses or brackets (caret under the unmatched one).
    """
    tokens: list[Token] = []
    position = 0
    while position < len(source):
        match = _TOKEN.match(source, position)
        if match is None:
            raise ParseError(f"unexpected character {source[position]!r}", source, position)
        kind = match.lastgroup
        text = match.group()
        if kind == "number":
            value = float(text)
            if not math.isfinite(value):
                raise ParseError(f"number {text} is too large", source, position)
            tokens.append(Token("number", text, position, value))
        elif kind in ("name", "op"):
            tokens.append(Token(kind, text, position))
        position = match.end()
    tokens.append(Token("end", "", len(source)))
    _check_brackets(tokens, source)
    return tokens


def _check_brackets(tokens: list[Token], source: str) -> None:
    stack: list[Token] = []
    for token in tokens:
        if token.kind != "op":
            continue
        if token.text in _CLOSING:
            stack.append(token)
        elif token.text in _OPENING:
            if not stack:
                raise ParseError(
                    f"unbalanced {token.text!r}: it closes nothing", source, token.position
                )
            opener = stack.pop()
            if _CLOSING[opener.text] != token.text:
                raise ParseError(
                    f"{token.text!r} does not match the {opener.text!r} at "
                    f"{_where(source, opener.position)}",
                    source,
                    token.position,
                )
    if stack:
        opener = stack[-1]
        raise ParseError(
            f"unbalanced {opener.text!r}: it is never closed (expected "
            f"{_CLOSING[opener.text]!r})",
            source,
            opener.position,
        )


def _where(source: str, position: int) -> str:
    before = source[:position]
    line = before.count("\n") + 1
    column = position - (before.rfind("\n") + 1) + 1
    return f"line {line}, column {column}"
