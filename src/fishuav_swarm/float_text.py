"""``repr(float)`` as compiled code: the CSV writer's text of float64 cells, byte for byte Python's.

Python writes a float as the shortest decimal string that reads back to the same double (the nearest such
string if several, a tie to the even digit), positional for a decimal exponent −4 < decpt <= 16, else
``d.ddde±XX``. :func:`shortest_digits` finds those digits with exact integer arithmetic: the value
m·2^e and its rounding interval [m − ½ulp, m + ½ulp] are scaled by 10^q = 5^q·2^q into integers (a 64 × 64 →
128-bit product shifted right, with a flag for "nothing was shifted out"), then digits are removed while the
interval still holds a shorter number (the digit-removal loop of Ryū, Adams 2018, here fed exact values instead
of tabled approximations, so no table and no error bound is needed). It covers 5^q < 2^63 and a right shift,
i.e. finite doubles with 2^-88 <= |x| < 2^52 (about 3e-27 to 4.5e15) and zeros; anything else (NaN, inf,
larger or smaller values) is left to ``repr`` by the caller (:func:`fast_cells`).

:func:`float_text` (the writer's entry point) and :func:`trajectory_lines` are checked against ``repr`` itself
(``test/test_float_text.py``: millions of random doubles of every magnitude, boundaries, integers, decimals).
"""

from __future__ import annotations

import numba
import numpy as np

_LOG10_2 = 0.30102999566398120
_MAX_Q = 27  # 5^27 < 2^63
_POW5 = np.array([5 ** q for q in range(_MAX_Q + 1)], dtype=np.uint64)
_POW10 = np.array([10 ** k for k in range(20)], dtype=np.uint64)
_MASK32 = np.uint64(0xFFFFFFFF)
_U0 = np.uint64(0)
_U1 = np.uint64(1)
_U10 = np.uint64(10)
_U32 = np.uint64(32)
_U64 = np.uint64(64)
_MANTISSA_MASK = np.uint64((1 << 52) - 1)
_HIDDEN = np.uint64(1 << 52)
_DIGITS_MAX = 24  # longest repr: "-1.2345678901234567e-100"
_ATTACKER = np.frombuffer(b"attacker", dtype=np.uint8).copy()


@numba.njit(cache=True)
def _mul_shift(a: np.uint64, b: np.uint64, shift: int) -> tuple[np.uint64, bool]:
    """floor(a·b / 2^shift) for 1 <= shift <= 127 (the quotient must fit 64 bits) and whether a·b is a multiple
    of 2^shift."""
    a0, a1 = a & _MASK32, a >> _U32
    b0, b1 = b & _MASK32, b >> _U32
    p00, p01, p10, p11 = a0 * b0, a0 * b1, a1 * b0, a1 * b1
    mid = (p00 >> _U32) + (p01 & _MASK32) + (p10 & _MASK32)
    lo = (p00 & _MASK32) | (mid << _U32)
    hi = p11 + (p01 >> _U32) + (p10 >> _U32) + (mid >> _U32)
    if shift < 64:
        s = np.uint64(shift)
        return (lo >> s) | (hi << (_U64 - s)), (lo & ((_U1 << s) - _U1)) == _U0
    s = np.uint64(shift - 64)
    low_bits = (hi & ((_U1 << s) - _U1)) if shift > 64 else _U0
    return hi >> s, lo == _U0 and low_bits == _U0


@numba.njit(cache=True)
def _scale(exponent_bits: int) -> tuple[int, int]:
    """(q, shift) of a normal double's biased exponent: 10^q = the scale, x·4·10^q = (4·m2·5^q) >> shift."""
    e2 = exponent_bits - 1075 - 2  # x = 4·m2 · 2^e2
    q = int(np.ceil(1.0 - e2 * _LOG10_2))  # 2^e2·10^q >= 10: the interval spans >= 20 units of the last digit
    return q, -e2 - q


@numba.njit(cache=True)
def covered(x: float) -> bool:
    """Whether :func:`shortest_digits` (so :func:`write_float`) handles x: zeros and normal doubles whose scale
    q <= 27 with a right shift (a function of the exponent bits only)."""
    bits = np.uint64(np.int64(np.float64(x).view(np.int64)))
    exponent_bits = int((bits >> np.uint64(52)) & np.uint64(0x7FF))
    if exponent_bits == 0:
        return (bits & _MANTISSA_MASK) == _U0
    if exponent_bits == 0x7FF:
        return False
    q, shift = _scale(exponent_bits)
    return 0 <= q <= _MAX_Q and shift >= 1


@numba.njit(cache=True)
def shortest_digits(x: float) -> tuple[bool, np.uint64, int]:
    """(covered, digits, exponent): |x| = digits·10^exponent with the fewest digits that read back to x, the
    nearest of them (ties to even), as ``repr``; covered False outside the range above (digits 0 for a zero)."""
    bits = np.uint64(np.int64(np.float64(x).view(np.int64)))
    exponent_bits = int((bits >> np.uint64(52)) & np.uint64(0x7FF))
    fraction = bits & _MANTISSA_MASK
    if exponent_bits == 0 and fraction == _U0:
        return True, _U0, 0
    if exponent_bits == 0 or exponent_bits == 0x7FF:  # subnormal, inf, NaN
        return False, _U0, 0
    m2 = _HIDDEN | fraction
    q, shift = _scale(exponent_bits)
    if q < 0 or q > _MAX_Q or shift < 1:
        return False, _U0, 0
    accept = (m2 & _U1) == _U0  # an even mantissa reads its interval's ends back to x
    mm_shift = _U1 if (fraction != _U0 or exponent_bits <= 1) else _U0  # the gap below a power of 2 is half
    mv = np.uint64(4) * m2
    pow5 = _POW5[q]
    # in units of 10^-q: x = vr (+ a fraction unless vr_exact), the interval's ends above and below
    vr, vr_exact = _mul_shift(mv, pow5, shift)
    hi, hi_exact = _mul_shift(mv + np.uint64(2), pow5, shift)
    lo, lo_exact = _mul_shift(mv - _U1 - mm_shift, pow5, shift)
    if hi_exact and not accept:
        hi -= _U1  # hi: the largest integer that reads back to x
    if not (lo_exact and accept):
        lo += _U1  # lo: the smallest one
    # remove digits while some multiple of the next power of 10 is still inside [lo, hi]; track the digits of
    # vr removed: the last one and whether every one before it (and vr's fraction) was 0
    digits, last, zeros, removed = vr, 0, vr_exact, 0
    while True:
        lo_next, hi_next = (lo + np.uint64(9)) // _U10, hi // _U10
        if lo_next > hi_next:
            break
        zeros = zeros and last == 0
        last = int(digits % _U10)
        digits //= _U10
        lo, hi = lo_next, hi_next
        removed += 1
    up = last > 5 or (last == 5 and (not zeros or (digits & _U1) == _U1))  # nearest, a tie to even
    output = digits + _U1 if up else digits
    if output > hi:
        output = digits
    if output < lo:
        output = digits + _U1
    return True, output, removed - q


@numba.njit(cache=True)
def _digit_count(value: np.uint64) -> int:
    count = 1
    while count < 20 and value >= _POW10[count]:
        count += 1
    return count


@numba.njit(cache=True)
def _put_digits(buffer: np.ndarray, start: int, value: np.uint64, count: int, point: int) -> int:
    """The ``count`` decimal digits of ``value`` from ``start``, a "." after the first ``point`` of them if
    0 < point < count; returns the position after them (written right to left, no scratch)."""
    end = start + count + (1 if 0 < point < count else 0)
    position = end
    for k in range(count - 1, -1, -1):
        if k == point - 1 and 0 < point < count:
            position -= 1
            buffer[position] = 46
        position -= 1
        buffer[position] = np.uint8(48 + int(value % _U10))
        value //= _U10
    return end


@numba.njit(cache=True)
def _write_uint(buffer: np.ndarray, position: int, value: np.uint64) -> int:
    """The decimal digits of ``value`` at ``position``; returns the position after them."""
    return _put_digits(buffer, position, value, _digit_count(value), 0)


@numba.njit(cache=True)
def write_float(buffer: np.ndarray, position: int, x: float) -> int:
    """``repr(x)`` as ASCII at ``position`` of ``buffer`` (room for 24 bytes); returns the end, or −1 if x is
    not covered (:func:`covered`), writing nothing then."""
    ok, output, exponent = shortest_digits(x)
    if not ok:
        return -1
    if np.signbit(x):
        buffer[position] = 45  # "-"
        position += 1
    if output == _U0:
        buffer[position], buffer[position + 1], buffer[position + 2] = 48, 46, 48  # "0.0"
        return position + 3
    count = _digit_count(output)
    point = count + exponent  # x = 0.d1d2...·10^point
    if -4 < point <= 16:  # positional
        if point <= 0:
            buffer[position], buffer[position + 1] = 48, 46  # "0."
            position += 2
            for _ in range(-point):
                buffer[position] = 48
                position += 1
            return _put_digits(buffer, position, output, count, 0)
        if point < count:
            return _put_digits(buffer, position, output, count, point)
        position = _put_digits(buffer, position, output, count, 0)
        for _ in range(point - count):
            buffer[position] = 48
            position += 1
        buffer[position], buffer[position + 1] = 46, 48  # ".0"
        return position + 2
    position = _put_digits(buffer, position, output, count, 1)  # d.ddd
    power = point - 1
    buffer[position] = 101  # "e"
    buffer[position + 1] = 45 if power < 0 else 43
    position += 2
    power = abs(power)
    if power < 10:
        buffer[position] = 48
        position += 1
    return _write_uint(buffer, position, np.uint64(power))


@numba.njit(cache=True)
def fast_cells(values: np.ndarray) -> np.ndarray:
    """(n,) bool: which of ``values`` :func:`write_float` covers (the others need ``repr``)."""
    out = np.empty(values.size, dtype=np.bool_)
    for k in range(values.size):
        out[k] = covered(values[k])
    return out


@numba.njit(cache=True)
def _float_lines_kernel(values: np.ndarray, fallback: np.ndarray, fallback_start: np.ndarray) -> np.ndarray:
    buffer = np.empty(values.size * (_DIGITS_MAX + 1), dtype=np.uint8)
    position = 0
    other = 0
    for k in range(values.size):
        end = write_float(buffer, position, values[k])
        if end < 0:
            for p in range(fallback_start[other], fallback_start[other + 1]):
                buffer[position] = fallback[p]
                position += 1
            other += 1
        else:
            position = end
        buffer[position] = 10
        position += 1
    return buffer[:position]


def _fallback_bytes(values: np.ndarray, fast: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``repr`` of the values :func:`write_float` does not cover, concatenated, and where each starts."""
    texts = [repr(v).encode("ascii") for v in values[~fast].tolist()]
    starts = np.zeros(len(texts) + 1, dtype=np.int64)
    if texts:
        np.cumsum([len(t) for t in texts], out=starts[1:])
    # always a read-only view, also when empty: one numba specialisation of the kernels that take it
    return np.frombuffer(b"".join(texts), dtype=np.uint8), starts


def float_text(values: np.ndarray) -> list[str]:
    """``[repr(v) for v in values.tolist()]`` of a float64 array, formatted by compiled code (``repr`` for the
    values it does not cover)."""
    values = np.ascontiguousarray(values, dtype=np.float64).ravel()
    if values.size == 0:
        return []
    fallback, starts = _fallback_bytes(values, fast_cells(values))
    return _float_lines_kernel(values, fallback, starts).tobytes().decode("ascii").split("\n")[:-1]


@numba.njit(cache=True)
def _write_int(buffer: np.ndarray, position: int, value: int) -> int:
    if value < 0:
        buffer[position] = 45
        position += 1
        value = -value
    return _write_uint(buffer, position, np.uint64(value))


@numba.njit(cache=True)
def _write_cell(buffer: np.ndarray, position: int, x: float, empty: bool, fallback: np.ndarray,
                fallback_start: np.ndarray, other: int) -> tuple[int, int]:
    """One float cell: nothing if ``empty``, else :func:`write_float` or the next ``repr`` text of ``fallback``."""
    if empty:
        return position, other
    end = write_float(buffer, position, x)
    if end >= 0:
        return end, other
    for p in range(fallback_start[other], fallback_start[other + 1]):
        buffer[position] = fallback[p]
        position += 1
    return position, other + 1


@numba.njit(cache=True)
def _trajectory_lines_kernel(stamps: np.ndarray, stamp_start: np.ndarray, row_step: np.ndarray, agent: np.ndarray,
                             uav: np.ndarray, zone: np.ndarray, floats: np.ndarray, empty: np.ndarray,
                             fallback: np.ndarray, fallback_start: np.ndarray) -> np.ndarray:
    rows, columns = floats.shape
    widest = 0
    for s in range(stamp_start.size - 1):
        widest = max(widest, stamp_start[s + 1] - stamp_start[s])
    buffer = np.empty(rows * (widest + 64 + columns * (_DIGITS_MAX + 1)), dtype=np.uint8)  # ids, role, commas
    position = 0
    other = 0
    for r in range(rows):
        s = row_step[r]
        for p in range(stamp_start[s], stamp_start[s + 1]):
            buffer[position] = stamps[p]
            position += 1
        buffer[position] = 44
        position = _write_int(buffer, position + 1, agent[r])
        buffer[position] = 44
        position += 1
        if uav[r]:
            buffer[position], buffer[position + 1], buffer[position + 2] = 117, 97, 118  # "uav"
            position += 3
        else:
            for c in range(_ATTACKER.size):
                buffer[position + c] = _ATTACKER[c]
            position += _ATTACKER.size
        for c in range(columns):
            buffer[position] = 44
            position += 1
            if c == 6:  # the zone sits between the velocities and the estimates
                if uav[r]:
                    position = _write_int(buffer, position, zone[r])
                buffer[position] = 44
                position += 1
            position, other = _write_cell(buffer, position, floats[r, c], empty[r, c], fallback, fallback_start,
                                          other)
        buffer[position], buffer[position + 1] = 13, 10  # "\r\n"
        position += 2
    return buffer[:position]


def trajectory_lines(stamps: list[str], row_step: np.ndarray, agent: np.ndarray, uav: np.ndarray, zone: np.ndarray,
                     floats: np.ndarray, empty: np.ndarray) -> str:
    """trajectories.csv lines ``t,agent,role,x..vz,zone,wf_*,wp_*...`` + CRLF: row r has the time text
    ``stamps[row_step[r]]``, its ``agent`` id, role ``uav`` (with ``zone``) or ``attacker`` (no zone), and the float
    cells ``floats[r]`` (positions, velocities, then estimates) as ``repr`` writes them, empty where ``empty``."""
    floats = np.ascontiguousarray(floats, dtype=np.float64)
    empty = np.ascontiguousarray(empty, dtype=np.bool_)
    if floats.ndim != 2 or floats.shape[1] < 7 or empty.shape != floats.shape:
        raise ValueError(f"floats must be (rows, >= 7) with a mask of the same shape, got {floats.shape}")
    written = ~empty.ravel()
    values = floats.ravel()[written]
    fallback, fallback_start = _fallback_bytes(values, fast_cells(values))
    encoded = [s.encode("ascii") for s in stamps]
    stamp_start = np.zeros(len(encoded) + 1, dtype=np.int64)
    np.cumsum([len(s) for s in encoded], out=stamp_start[1:])
    stamp_bytes = np.frombuffer(b"".join(encoded), dtype=np.uint8) if stamp_start[-1] else np.zeros(1, np.uint8)
    lines = _trajectory_lines_kernel(stamp_bytes, stamp_start, np.ascontiguousarray(row_step, dtype=np.int64),
                                     np.ascontiguousarray(agent, dtype=np.int64), np.ascontiguousarray(uav, dtype=bool),
                                     np.ascontiguousarray(zone, dtype=np.int64), floats, empty, fallback,
                                     fallback_start)
    return lines.tobytes().decode("ascii")
