"""Measurement noise without numpy: the draws of ``numpy.random.default_rng(seed).uniform``, bit for bit.

The plant's noise (Sec. 5, Figs. 8-12: uniform noise on the measured outputs) must be the same in
every host that runs the plant FMU, including a C host whose embedded interpreter carries no numpy
(the FMU is self-contained).  This module is numpy's default generator written out in integers:

- ``SeedSequence(seed)`` (numpy/random/bit_generator.pyx): the seed's 32-bit words hashed into a pool
  of four words (``_seed_pool``), and the pool expanded into the generator's 256-bit seed
  (``_generate_state``);
- PCG64 (O'Neill's PCG-XSL-RR 128/64): a 128-bit linear congruential state, advanced before each
  draw, and a 64-bit output by xor-shift-low and a random rotation (``next_uint64``);
- a double in [0, 1) from the top 53 bits of a draw, and ``low + (high - low) * u``, as numpy's
  ``random_uniform``.

Python integers are exact, so the draws do not depend on the CPU or the Python version.
``tests/test_plant.py`` compares them with numpy's for many seeds.
"""

from __future__ import annotations

from . import snapshot

_MASK32 = 0xFFFFFFFF
_MASK64 = (1 << 64) - 1
_MASK128 = (1 << 128) - 1
# SeedSequence's hash constants
_INIT_A, _MULT_A, _INIT_B, _MULT_B = 0x43B0D7E5, 0x931E8875, 0x8B51F9DD, 0x58F38DED
_MIX_MULT_L, _MIX_MULT_R = 0xCA01F9DD, 0x4973F715
_POOL_SIZE = 4
# PCG64's 128-bit multiplier
_PCG_MULT = (2549297995355413924 << 64) + 4865540595714422341
_TO_UNIT = 1.0 / 9007199254740992.0  # 2**-53


def _seed_pool(seed: int) -> list[int]:
    """SeedSequence's entropy pool (four 32-bit words) of a non-negative integer seed."""
    words = []
    n = seed
    while True:
        words.append(n & _MASK32)
        n >>= 32
        if not n:
            break
    hash_const = _INIT_A

    def hashmix(value: int) -> int:
        nonlocal hash_const
        value = (value ^ hash_const) & _MASK32
        hash_const = (hash_const * _MULT_A) & _MASK32
        value = (value * hash_const) & _MASK32
        return value ^ (value >> 16)

    def mix(x: int, y: int) -> int:
        r = (_MIX_MULT_L * x - _MIX_MULT_R * y) & _MASK32
        return r ^ (r >> 16)

    pool = [hashmix(words[i] if i < len(words) else 0) for i in range(_POOL_SIZE)]
    for src in range(_POOL_SIZE):
        for dst in range(_POOL_SIZE):
            if src != dst:
                pool[dst] = mix(pool[dst], hashmix(pool[src]))
    for src in range(_POOL_SIZE, len(words)):
        for dst in range(_POOL_SIZE):
            pool[dst] = mix(pool[dst], hashmix(words[src]))
    return pool


def _generate_state(pool: list[int], n_words: int) -> list[int]:
    """SeedSequence.generate_state: ``n_words`` 32-bit words from the pool."""
    hash_const = _INIT_B
    out = []
    for i in range(n_words):
        value = (pool[i % _POOL_SIZE] ^ hash_const) & _MASK32
        hash_const = (hash_const * _MULT_B) & _MASK32
        value = (value * hash_const) & _MASK32
        out.append(value ^ (value >> 16))
    return out


class UniformNoise:
    """The generator of ``numpy.random.default_rng(seed)``, drawing uniform noise as its ``uniform``."""

    def __init__(self, seed: int = 0) -> None:
        seed = int(seed)
        if seed < 0:
            raise ValueError(f"a noise seed must be >= 0, got {seed}")
        w = _generate_state(_seed_pool(seed), 8)
        u = [w[2 * i] | (w[2 * i + 1] << 32) for i in range(4)]  # four uint64, little-endian pairs
        initstate, initseq = (u[0] << 64) | u[1], (u[2] << 64) | u[3]
        self.increment = ((initseq << 1) | 1) & _MASK128
        self.state = 0
        self._advance()
        self.state = (self.state + initstate) & _MASK128
        self._advance()

    def getstate(self) -> dict:
        """The generator's state as plain data (``snapshot``): the 128-bit ``state`` and ``increment``."""
        return {"state": self.state, "increment": self.increment}

    def setstate(self, state: dict) -> None:
        """Continue from ``getstate()``'s data: checked (``ValueError`` naming the field) before it is set."""
        s = snapshot.checked(state, self.getstate(), "UniformNoise")
        if not 0 <= s["state"] <= _MASK128:
            raise ValueError(f"field 'UniformNoise.state': {s['state']} is not a 128-bit unsigned integer")
        if not 0 < s["increment"] <= _MASK128 or not s["increment"] & 1:
            raise ValueError(f"field 'UniformNoise.increment': {s['increment']} is not an odd 128-bit integer")
        self.state, self.increment = s["state"], s["increment"]

    def _advance(self) -> None:
        self.state = (self.state * _PCG_MULT + self.increment) & _MASK128

    def next_uint64(self) -> int:
        """One PCG-XSL-RR draw."""
        self._advance()
        s = self.state
        x = ((s >> 64) ^ s) & _MASK64
        r = s >> 122
        return ((x >> r) | (x << (-r & 63))) & _MASK64

    def uniform(self, low: float, high: float, size: int) -> list[float]:
        """``size`` draws from [low, high), as ``Generator.uniform(low, high, size)``."""
        span = high - low
        return [low + span * ((self.next_uint64() >> 11) * _TO_UNIT) for _ in range(size)]
