"""bfcdem's user-facing layer: the script API, case files, output and the command line.

A study written in Python needs only the names below (and those of ``fluid`` and
``grids``): a :class:`Simulation` of :class:`Species` between walls (:class:`Drum`,
:class:`Plane`, :class:`Triangles`, or a grid's wall faces through
``Simulation.add_grid``), filled by :func:`fill_drum` or :func:`release_in_box`, with a
fluid (``Simulation.add_fluid``, a :class:`FluidCoupling`); then the drum analysis of
its position :class:`Samples`.  Case files (:func:`load_case`, :func:`build`) make the
same objects through the same calls; :func:`run_case` runs a case as ``bfcdem run``
does (:func:`prepare_run` gives it before its first step).
"""
from particles.species import Species
from particles.walls import Drum, Plane, Triangles

from .analysis import angle_of_repose, axial_profiles, end_slice_fraction, lacey_index, top_view_maps
from .case import Case, CaseError, load_case, parse_case
from .fill import fill_drum
from .fluid_coupling import FluidCoupling
from .run import RunOutcome, prepare_run, run_case
from .runner import Run, build
from .samples import Samples, drum_geometry, read_samples
from .simulation import RunInterrupted, Simulation
from .transport import release_in_box

__all__ = ["Simulation", "RunInterrupted", "Species", "Drum", "Plane", "Triangles", "fill_drum", "release_in_box",
           "FluidCoupling", "Case", "CaseError", "load_case", "parse_case", "build", "Run",
           "Samples", "read_samples", "drum_geometry", "angle_of_repose", "lacey_index", "axial_profiles",
           "end_slice_fraction", "top_view_maps", "run_case", "prepare_run", "RunOutcome"]
