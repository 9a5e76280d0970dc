"""The C types of the generated code, chosen from proven bounds: the one C type table."""

from __future__ import annotations

from hypersnn_codegen.errors import HypersnnError

INT32_MAX = 2**31 - 1
INT64_MAX = 2**63 - 1

CTYPE_BYTES = {"int8_t": 1, "uint8_t": 1, "int16_t": 2, "uint16_t": 2, "int32_t": 4, "uint32_t": 4,
               "int64_t": 8, "float": 4}

# An accumulator's largest value as a C literal, and the suffix its proven bound needs to be
# compared with it in a static assertion.
ACC_MAX = {"int32_t": ("2147483647", "LL"), "int64_t": ("INT64_MAX", "ULL")}
ACC_LIMIT = {"int32_t": 2**31 - 1, "int64_t": 2**63 - 1}  # the same, as integers


def signed_ctype(max_abs: int) -> str:
    """Smallest C fixed-width signed type that holds [-max_abs, max_abs]."""
    for bits in (8, 16, 32, 64):
        if max_abs <= 2 ** (bits - 1) - 1:
            return f"int{bits}_t"
    raise HypersnnError(f"value bound {max_abs} does not fit a 64-bit integer")


def unsigned_ctype(largest: int, at_least: int = 8) -> str:
    """Smallest C fixed-width unsigned type of at least `at_least` bits that holds
    [0, largest]: the one place the C's index tables and counts get their type. Indices
    (positions, live neurons, lane order, active columns) take at_least=16, so every model
    that needed no more keeps the uint16_t its header always had; uint32_t above 65535."""
    for bits in (8, 16, 32, 64):
        if bits >= at_least and largest <= 2**bits - 1:
            return f"uint{bits}_t"
    raise HypersnnError(f"value bound {largest} does not fit a 64-bit integer")


def index_ctype(largest: int) -> str:
    """The C type of a table entry or local holding an index up to `largest`."""
    return unsigned_ctype(largest, at_least=16)


def counter_ctype(bound: int) -> str:
    """The C type of a loop counter that counts up to `bound` (reaching it to end the
    loop): `int` where that fits in 16 bits (its size on AVR and MSP430), int32_t above."""
    if bound <= 2**15 - 1:
        return "int"
    if bound <= 2**31 - 1:
        return "int32_t"
    raise HypersnnError(f"a loop over {bound} items: at most {2**31 - 1} are supported")


def ctype_bytes(ctype: str) -> int:
    return CTYPE_BYTES[ctype]


def accumulator_ctype(bound: int, what: str) -> str:
    """int32_t where the proven bound allows it, int64_t otherwise, else refuse."""
    if bound <= INT32_MAX:
        return "int32_t"
    if bound <= INT64_MAX:
        return "int64_t"
    raise HypersnnError(f"{what}: worst-case accumulator {bound} overflows 64 bits")
