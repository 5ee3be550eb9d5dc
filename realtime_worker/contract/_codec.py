"""Strict msgpack (de)serialisation helpers shared by the contract modules (no I/O)."""

from __future__ import annotations

import math
from enum import StrEnum
from typing import Any, Final, TypeAlias, TypeVar

import msgpack  # type: ignore[import-untyped]

VERSION: Final = 1

ParamValue: TypeAlias = float | int | bool | str
_E = TypeVar("_E", bound=StrEnum)


class ContractError(ValueError):
    """A key or payload that does not follow this contract; the message names the problem."""


class Reader:
    """Typed access to a decoded msgpack map; every error names payload and field."""

    def __init__(self, what: str, obj: object, versioned: bool = True) -> None:
        if not isinstance(obj, dict):
            raise ContractError(f"{what}: expected a map, got {type(obj).__name__}")
        self.what, self.obj = what, obj
        self.seen: set[str] = set()
        if versioned:
            v = self.raw("v")
            if v != VERSION or isinstance(v, bool):
                raise ContractError(f"{what}: unsupported version {v!r} (supported: {VERSION})")

    def _fail(self, key: str, expected: str, got: object) -> ContractError:
        return ContractError(
            f"{self.what}.{key}: expected {expected}, got {type(got).__name__} {got!r:.60}"
        )

    def has(self, key: str) -> bool:
        return key in self.obj

    def raw(self, key: str) -> Any:
        if key not in self.obj:
            raise ContractError(f"{self.what}: missing field {key!r}")
        self.seen.add(key)
        return self.obj[key]

    def str_(self, key: str, optional: bool = False) -> Any:
        x = self.raw(key)
        if (x is None and optional) or isinstance(x, str):
            return x
        raise self._fail(key, "str" + (" or nil" if optional else ""), x)

    def int_(self, key: str, lo: int | None = None) -> int:
        x = self.raw(key)
        if not isinstance(x, int) or isinstance(x, bool):
            raise self._fail(key, "int", x)
        if lo is not None and x < lo:
            raise ContractError(f"{self.what}.{key}: {x} is below {lo}")
        return x

    def float_(self, key: str, lo: float | None = None, hi: float | None = None) -> float:
        x = self.raw(key)
        if not isinstance(x, int | float) or isinstance(x, bool) or not math.isfinite(x):
            raise self._fail(key, "finite number", x)
        if (lo is not None and x < lo) or (hi is not None and x > hi):
            raise ContractError(f"{self.what}.{key}: {x} outside [{lo}, {hi}]")
        return float(x)

    def opt_float(self, key: str) -> float | None:
        return None if self.raw(key) is None else self.float_(key)

    def bool_(self, key: str) -> bool:
        x = self.raw(key)
        if not isinstance(x, bool):
            raise self._fail(key, "bool", x)
        return x

    def enum(self, key: str, cls: type[_E]) -> _E:
        x = self.str_(key)
        try:
            return cls(x)
        except ValueError:
            allowed = ", ".join(m.value for m in cls)
            raise ContractError(f"{self.what}.{key}: {x!r} is not one of {allowed}") from None

    def str_list(self, key: str) -> tuple[str, ...]:
        x = self.raw(key)
        if not isinstance(x, list) or not all(isinstance(i, str) for i in x):
            raise self._fail(key, "list of str", x)
        return tuple(x)

    def map_(self, key: str) -> dict[str, Any]:
        x = self.raw(key)
        if not isinstance(x, dict) or not all(isinstance(k, str) for k in x):
            raise self._fail(key, "map with str keys", x)
        return x

    def list_(self, key: str) -> list[Any]:
        x = self.raw(key)
        if not isinstance(x, list):
            raise self._fail(key, "list", x)
        return x

    def done(self) -> None:
        extra = sorted(str(k) for k in self.obj if k not in self.seen)
        if extra:
            raise ContractError(f"{self.what}: unknown field(s) {', '.join(extra)}")


def pack(what: str, obj: dict[str, Any]) -> bytes:
    try:
        return msgpack.packb(obj, use_bin_type=True)  # type: ignore[no-any-return]
    except (TypeError, ValueError, OverflowError) as exc:
        raise ContractError(f"{what}: cannot encode: {exc}") from exc


def unpack(what: str, data: bytes | bytearray | memoryview, versioned: bool = True) -> Reader:
    try:
        obj = msgpack.unpackb(bytes(data), raw=False, strict_map_key=True)
    except (ValueError, TypeError, msgpack.UnpackException) as exc:
        raise ContractError(f"{what}: malformed msgpack ({type(exc).__name__}: {exc})") from exc
    return Reader(what, obj, versioned)


def param_value(what: str, x: object) -> ParamValue:
    if isinstance(x, bool | str) or (isinstance(x, float) and math.isfinite(x)):
        return x
    if isinstance(x, int):
        fits_int64(x, what)
        return x
    raise ContractError(f"{what}: expected finite number, bool or str, got {x!r:.60}")


# Integers a parameter value may be: what msgpack carries as a signed integer.
INT64_MIN, INT64_MAX = -(1 << 63), (1 << 63) - 1


def fits_int64(x: object, what: str = "") -> Any:
    """``x`` unchanged, unless it is an integer outside the signed 64-bit range."""
    if isinstance(x, int) and not isinstance(x, bool) and not INT64_MIN <= x <= INT64_MAX:
        digits = len(str(abs(x)))
        raise ContractError(f"{what + ': ' if what else ''}an integer of {digits} digits is "
                            f"out of the 64-bit range ({INT64_MIN}..{INT64_MAX})")
    return x


