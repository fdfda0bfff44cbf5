"""Particle state as a structure of contiguous arrays.

The field list is declared once (:data:`PARTICLE_FIELDS`) and reused wherever whole
particles move: reordering, migration between ranks, checkpoints.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import huge_pages
from .species import Species

#: name -> (dtype, components). Components 3 means an (N, 3) array.
PARTICLE_FIELDS: dict[str, tuple[type, int]] = {
    "position": (np.float64, 3),          # x_p [m]
    "velocity": (np.float64, 3),          # v_p [m/s]
    "angular_velocity": (np.float64, 3),  # ω_p [rad/s]
    "radius": (np.float64, 1),            # r [m]
    "mass": (np.float64, 1),              # m [kg]
    "inertia": (np.float64, 1),           # I = 2/5 m r² [kg m²]
    "species": (np.int64, 1),             # index into the species list
    "ids": (np.int64, 1),                 # global particle id, unique, never reused
}


def common_value(values: np.ndarray) -> float:
    """The value all of ``values`` share, or 0 when they differ or there are none: a bed
    of one size or one mass lets the kernels take it once instead of per particle."""
    if values.size == 0 or values.min() != values.max():
        return 0.0
    return float(values[0])


@dataclass
class ParticleState:
    """Structure of arrays; every array is C-contiguous with N rows."""

    position: np.ndarray
    velocity: np.ndarray
    angular_velocity: np.ndarray
    radius: np.ndarray
    mass: np.ndarray
    inertia: np.ndarray
    species: np.ndarray
    ids: np.ndarray

    def __post_init__(self):
        n = len(self.ids)
        for name, (dtype, comps) in PARTICLE_FIELDS.items():
            arr = np.ascontiguousarray(getattr(self, name), dtype=dtype)
            shape = (n, 3) if comps == 3 else (n,)
            if arr.shape != shape:
                raise ValueError(f"particle field {name!r} has shape {arr.shape}; expected {shape}")
            setattr(self, name, arr)

    @property
    def n(self) -> int:
        return len(self.ids)

    @classmethod
    def empty(cls, n: int = 0) -> ParticleState:
        kw = {}
        for name, (dtype, comps) in PARTICLE_FIELDS.items():
            kw[name] = np.zeros((n, 3) if comps == 3 else (n,), dtype=dtype)
        return cls(**kw)

    @classmethod
    def from_species(cls, species: list[Species], species_index, position, velocity=None,
                     angular_velocity=None, ids=None) -> ParticleState:
        """Particles of the given species at the given positions (at rest by default)."""
        species_index = np.asarray(species_index, dtype=np.int64).reshape(-1)
        position = np.asarray(position, dtype=np.float64).reshape(-1, 3)
        n = len(position)
        if species_index.size == 1 and n != 1:
            species_index = np.full(n, species_index[0], dtype=np.int64)
        if len(species_index) != n:
            raise ValueError(f"species index has {len(species_index)} entries for {n} positions")
        if n and (species_index.min() < 0 or species_index.max() >= len(species)):
            raise ValueError(f"species index out of range: allowed 0..{len(species) - 1}")
        radius = np.array([s.radius for s in species])[species_index]
        mass = np.array([s.mass for s in species])[species_index]
        inertia = np.array([s.moment_of_inertia for s in species])[species_index]
        zeros = np.zeros((n, 3))
        return cls(position=position,
                   velocity=zeros.copy() if velocity is None else np.asarray(velocity, float).reshape(n, 3),
                   angular_velocity=zeros.copy() if angular_velocity is None
                   else np.asarray(angular_velocity, float).reshape(n, 3),
                   radius=radius, mass=mass, inertia=inertia, species=species_index,
                   ids=np.arange(n, dtype=np.int64) if ids is None else np.asarray(ids, np.int64))

    def take(self, index) -> ParticleState:
        """A new state with the rows ``index`` (any integer index array or mask)."""
        return ParticleState(**{name: getattr(self, name)[index] for name in PARTICLE_FIELDS})

    def reorder(self, order: np.ndarray) -> None:
        """Permute every field in place by ``order`` (new row k = old row order[k])."""
        for name in PARTICLE_FIELDS:
            setattr(self, name, huge_pages.take_rows(getattr(self, name), order))

    @staticmethod
    def concatenate(states: list[ParticleState]) -> ParticleState:
        return ParticleState(**{name: huge_pages.concatenate([getattr(s, name) for s in states])
                                for name in PARTICLE_FIELDS})

    def kinetic_energy(self) -> float:
        """Translational plus rotational kinetic energy [J]."""
        return float(0.5 * np.sum(self.mass * np.einsum("ij,ij->i", self.velocity, self.velocity))
                     + 0.5 * np.sum(self.inertia * np.einsum("ij,ij->i", self.angular_velocity,
                                                              self.angular_velocity)))

    def nbytes(self) -> int:
        return sum(getattr(self, name).nbytes for name in PARTICLE_FIELDS)


@dataclass
class ContactRecords:
    """Every contact's tangential spring keyed by global ids, the form in which springs
    survive a renumbering, move with a migrating particle and go into a checkpoint.

    ``pair_keys`` (K, 2): the pair's ids, lower first; ``pair_history`` (K, 3): ξ in the
    lower id's frame; ``wall_keys`` (W, 2): (particle id, wall element);
    ``wall_history`` (W, 3)."""

    pair_keys: np.ndarray
    pair_history: np.ndarray
    wall_keys: np.ndarray
    wall_history: np.ndarray

    #: the arrays' dtypes, in field order (for an exchange of records between ranks)
    DTYPES = (np.int64, np.float64, np.int64, np.float64)

    @classmethod
    def empty(cls) -> ContactRecords:
        return cls(np.zeros((0, 2), np.int64), np.zeros((0, 3)), np.zeros((0, 2), np.int64), np.zeros((0, 3)))

    def arrays(self) -> tuple:
        return self.pair_keys, self.pair_history, self.wall_keys, self.wall_history

    @classmethod
    def concatenate(cls, records: list[ContactRecords]) -> ContactRecords:
        return cls(*(np.concatenate(parts) for parts in zip(*(r.arrays() for r in records), strict=True)))

    def involving(self, ids: np.ndarray) -> ContactRecords:
        """The records of the contacts of the particles ``ids`` (a pair when either
        member is one of them)."""
        pairs = np.isin(self.pair_keys[:, 0], ids) | np.isin(self.pair_keys[:, 1], ids)
        walls = np.isin(self.wall_keys[:, 0], ids)
        return ContactRecords(self.pair_keys[pairs], self.pair_history[pairs], self.wall_keys[walls],
                              self.wall_history[walls])

    def __len__(self) -> int:
        return len(self.pair_keys) + len(self.wall_keys)

    def __iter__(self):
        """Unpacks as (pair_keys, pair_history, wall_keys, wall_history)."""
        return iter(self.arrays())

    def __getitem__(self, k: int) -> np.ndarray:
        return self.arrays()[k]
