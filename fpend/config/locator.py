"""Line numbers: the line of every key, table header and array item of a valid TOML text."""

from __future__ import annotations

import bisect
import re
import tomllib
from collections.abc import Sequence

_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")


class _Locator:
    """Line of every key, table header and array item of a valid TOML text."""

    def __init__(self, text: str) -> None:
        self.text = text
        self.lines: dict[tuple[str, ...], int] = {}
        self._starts = [0] + [m.end() for m in re.finditer("\n", text)]
        self._aot: dict[tuple[str, ...], int] = {}
        self.pos = 0
        try:
            self._document()
        except (IndexError, ValueError, tomllib.TOMLDecodeError):
            pass  # keep what was found: lines are a help, not a must

    def line(self, path: Sequence[str | int]) -> int | None:
        """Line of ``path``, else of its nearest located ancestor, else None."""
        parts = tuple(str(p) for p in path)
        for k in range(len(parts), 0, -1):
            if parts[:k] in self.lines:
                return self.lines[parts[:k]]
        return None

    # -- scanning helpers
    def _line_at(self, pos: int) -> int:
        return bisect.bisect_right(self._starts, pos)

    def _record(self, path: tuple[str, ...], pos: int, exact: bool = True) -> None:
        line = self._line_at(pos)
        for k in range(1, len(path)):
            self.lines.setdefault(path[:k], line)
        if exact:
            self.lines[path] = line
        else:
            self.lines.setdefault(path, line)

    def _peek(self, s: str) -> bool:
        return self.text.startswith(s, self.pos)

    def _skip(self, newlines: bool) -> None:
        """Skip blanks and comments (and newlines when asked)."""
        text = self.text
        while self.pos < len(text):
            c = text[self.pos]
            if c in " \t" or (newlines and c in "\r\n"):
                self.pos += 1
            elif c == "#":
                end = text.find("\n", self.pos)
                self.pos = len(text) if end < 0 else end
            else:
                break

    def _key(self) -> tuple[str, ...]:
        parts = []
        while True:
            self._skip(False)
            start = self.pos
            if self._peek('"') or self._peek("'"):
                self._string()
                parts.append(tomllib.loads("k = " + self.text[start : self.pos])["k"])
            else:
                m = _BARE_KEY.match(self.text, self.pos)
                if not m:
                    raise ValueError("no key")
                parts.append(m.group())
                self.pos = m.end()
            self._skip(False)
            if not self._peek("."):
                return tuple(parts)
            self.pos += 1

    def _string(self) -> None:
        text = self.text
        for quote in ('"""', "'''", '"', "'"):
            if text.startswith(quote, self.pos):
                break
        self.pos += len(quote)
        while True:
            if quote[0] == '"' and text[self.pos] == "\\":
                self.pos += 2
            elif text.startswith(quote, self.pos):
                run = len(quote)
                if len(quote) == 3:  # up to two quotes may end the content
                    while run < 5 and self.pos + run < len(text) and text[self.pos + run] == quote[0]:
                        run += 1
                self.pos += run
                return
            else:
                self.pos += 1

    # -- grammar
    def _resolve(self, parts: tuple[str, ...], array: bool) -> tuple[str, ...]:
        path: tuple[str, ...] = ()
        for k, part in enumerate(parts):
            path += (part,)
            if array and k == len(parts) - 1:
                index = self._aot.get(path, 0)
                self._aot[path] = index + 1
                path += (str(index),)
            elif path in self._aot:
                path += (str(self._aot[path] - 1),)
        return path

    def _document(self) -> None:
        table: tuple[str, ...] = ()
        while True:
            self._skip(True)
            if self.pos >= len(self.text):
                return
            start = self.pos
            if self._peek("["):
                array = self._peek("[[")
                self.pos += 2 if array else 1
                parts = self._key()
                self.pos += 2 if array else 1
                table = self._resolve(parts, array)
                if len(table) > 1:
                    self._record(table[:-1], start, exact=False)
                self._record(table, start)
            else:
                path = table + self._key()
                self._record(path, start)
                self.pos += 1  # '='
                self._value(path)

    def _value(self, path: tuple[str, ...]) -> None:
        self._skip(False)
        text = self.text
        c = text[self.pos]
        if c in "\"'":
            self._string()
        elif c in "[{":
            closing = "]" if c == "[" else "}"
            self.pos += 1
            index = 0
            while True:
                self._skip(True)
                if text[self.pos] == closing:
                    self.pos += 1
                    return
                if text[self.pos] == ",":
                    self.pos += 1
                    index += 1
                    continue
                if c == "[":
                    item = path + (str(index),)
                    self._record(item, self.pos)
                else:
                    start = self.pos
                    item = path + self._key()
                    self._record(item, start)
                    self.pos += 1  # '='
                self._value(item)
        else:
            while self.pos < len(text) and text[self.pos] not in ",]}#\r\n":
                self.pos += 1
