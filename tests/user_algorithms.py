"""Algorithms written the way a user writes them, shared by several test modules."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

import dqnav


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class UserForm:
    """A user's algorithm exposing its bilinear form, unrelated to Bilinear by type.

    k = 2, no history; M (2, 2) is read in its strict upper triangle only, and nothing is
    checked at construction (as a user's class would not).
    """

    M: jax.Array
    k = 2
    history = 0

    def bilinear_coefficients(self):
        return jnp.triu(self.M, 1)

    def dual_rotation_vector(self, p, b):
        return dqnav.Bilinear(self.bilinear_coefficients(), 2).dual_rotation_vector(p, b)
