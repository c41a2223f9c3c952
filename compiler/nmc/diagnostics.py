"""Source positions and the compiler's diagnostics.

Every mistake in a model is an ``NmError`` subclass with a stable code and a
message it writes itself; ``render`` prints it as
``file:line:col: error: ...`` followed by the source line and a caret under
the span. The driver collects several, sorted by position, before stopping.
"""
from __future__ import annotations

import difflib
import re
from dataclasses import dataclass


@dataclass(frozen=True)
class SourcePos:
    """One-based position and span of a construct in a .nm file."""

    file: str
    line: int
    col: int
    end_line: int
    end_col: int

    @staticmethod
    def from_meta(file: str, meta) -> "SourcePos":
        """From a lark ``meta`` or ``Token`` (both carry line/column/end_*)."""
        return SourcePos(file, meta.line, meta.column, meta.end_line, meta.end_column)

    def __str__(self) -> str:
        return f"{self.file}:{self.line}:{self.col}"


class NmError(Exception):
    """A diagnostic about a model. Subclasses set ``code``."""

    code = "E000"

    def __init__(self, pos: SourcePos | None, message: str, note: str | None = None):
        super().__init__(message)
        self.pos = pos
        self.message = message
        self.note = note

    def sort_key(self):
        p = self.pos
        return (p.file, p.line, p.col) if p else ("", 0, 0)


class NmSyntaxError(NmError):
    code = "E001"


class UnknownName(NmError):
    code = "E002"


class DuplicateName(NmError):
    code = "E003"


class UnitMismatch(NmError):
    code = "E004"


class NotAState(NmError):
    code = "E005"


class MissingDerivative(NmError):
    code = "E006"


class DependencyCycle(NmError):
    code = "E007"


class ArgumentError(NmError):
    code = "E008"


class ShadowsBuiltin(NmError):
    code = "E009"


class NotConstant(NmError):
    code = "E010"


class FileError(NmError):
    code = "E011"


class TypeMismatch(NmError):
    code = "E012"


class ShapeMismatch(NmError):
    """An array of instances used where one value is meant, or arrays of
    different sizes combined."""

    code = "E015"


class LimitExceeded(NmError):
    """A model beyond one of the compiler's documented size limits."""

    code = "E014"


class MechanicsError(NmError):
    """A skeleton that cannot be built: no ground, a closed loop, a body
    without mass, an axis without direction."""

    code = "E016"


class NmErrors(Exception):
    """Several diagnostics at once, sorted by position."""

    def __init__(self, errors: list[NmError], sources: dict | None = None):
        # one of each (a statement a variant inherits is checked with each variant)
        unique = {(e.sort_key(), type(e), e.message): e for e in errors}
        self.errors = sorted(unique.values(), key=NmError.sort_key)
        self.sources = sources or {}  # file -> text of every file involved (used libraries)
        super().__init__("\n".join(e.message for e in self.errors))


def did_you_mean(name: str, candidates) -> str:
    """`` (did you mean 'x'?)`` for the closest candidate, or ''."""
    close = difflib.get_close_matches(name, sorted(set(candidates)), n=1, cutoff=0.6)
    return f" (did you mean '{close[0]}'?)" if close else ""


QUOTE_WIDTH = 100  # characters of a source line shown; a longer one is cut around the caret
# The control characters a model file may not hold (parse.py): C0 but tab,
# newline and carriage return, DEL, C1, and the text-direction controls, with
# which a file reads other than it parses. A regex character class.
CONTROL_CHARS = "\x00-\x08\x0b\x0c\x0e-\x1f\x7f-\x9f\u202a-\u202e\u2066-\u2069"
# What a terminal would act on or break a line at: shown, not printed.
_UNPRINTABLE = re.compile(f"[{CONTROL_CHARS}\t\n\r\u2028\u2029]")


def source_lines(text: str) -> list[str]:
    """A model's lines as its positions count them: split at newlines only
    (str.splitlines also splits at a lone carriage return, U+2028 and
    others, which put the caret of a later line under an earlier one), a
    CRLF's carriage return dropped."""
    return [line[:-1] if line.endswith("\r") else line for line in text.split("\n")]


def _visible(line: str) -> str:
    """line with each control character one visible one (a C0 control its
    Unicode picture, U+2400 + code; any other U+FFFD), so that a quoted line
    cannot move the cursor or recolour the terminal and the caret under it
    stays in its column."""
    return _UNPRINTABLE.sub(lambda m: chr(0x2400 + ord(m.group())) if m.group() < " "
                            else "\u2421" if m.group() == "\x7f" else "\ufffd", line)


def render(err: NmError, sources: dict[str, str]) -> str:
    """``file:line:col: error: message``, the source line, and a caret."""
    message = _visible(err.message)  # (it may quote a data file's text)
    if err.pos is None:
        out = f"error: {message}"
    else:
        p = err.pos
        out = f"{p}: error: {message}"
        text = sources.get(p.file)
        if text is not None:
            lines = source_lines(text)
            if 1 <= p.line <= len(lines):
                src = _visible(lines[p.line - 1].expandtabs(1))
                width = (p.end_col - p.col) if p.end_line == p.line else len(src) - p.col + 1
                col, width = p.col, max(1, width)
                if len(src) > QUOTE_WIDTH:  # a window of a long line around the caret
                    start = max(0, min(col - 1 - QUOTE_WIDTH // 4, len(src) - QUOTE_WIDTH))
                    src = ("..." if start else "") + src[start:start + QUOTE_WIDTH] + \
                        ("..." if start + QUOTE_WIDTH < len(src) else "")
                    col = col - start + (3 if start else 0)
                    width = max(1, min(width, QUOTE_WIDTH - (col - 1) + (3 if start else 0)))
                gutter = f"{p.line:5d} | "
                out += f"\n{gutter}{src}\n{' ' * (len(gutter) - 2)}| {' ' * (col - 1)}{'^' * width}"
    if err.note:
        out += f"\n  note: {_visible(err.note)}"
    return out
