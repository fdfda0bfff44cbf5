"""bfcdem's user-facing layer: the script API, case files, output and the command line."""
from particles.species import Species
from particles.walls import Drum, Plane, Triangles

from .case import Case, CaseError, load_case, parse_case
from .fill import fill_drum
from .simulation import Simulation

__all__ = ["Simulation", "Species", "Drum", "Plane", "Triangles", "fill_drum", "Case", "CaseError",
           "load_case", "parse_case"]
