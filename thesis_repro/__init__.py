"""thesis_repro — reproducible kernel for *Eigenvalue analysis of amorphous solids consisting of
frictional grains under athermal quasistatic shear*.

Internal units: large-grain diameter d = 1, its mass m = 1, normal stiffness k_N = 1.
"""
from thesis_repro.kernel.model import ContactModel, thesis_hertz, thesis_harmonic
from thesis_repro.kernel.packing import Packing, new_packing, bidisperse_diameters, box_side
from thesis_repro.kernel.integrate import (
    evaluate_forces, velocity_verlet, fire, FireParams, RelaxStatus, NotConvergedError)
from thesis_repro.protocols.prepare import (
    F_TH, random_start, compress, switch_on_friction, relax, relax_damped, step_strain,
    shear_stress, residual, prepare, rescale_to)
from thesis_repro.analysis.matrices import stress_tensor, pressure
from thesis_repro.store.interchange import (
    load, read_packing, save, write_lammps_data, read_lammps_data, write_lammps_dump,
    read_lammps_dump, write_gsd, read_gsd, InterchangeError)
from thesis_repro.app.analyze import analyze, Analysis, AnalysisError

__version__ = "0.1.0"

__all__ = [
    "ContactModel", "thesis_hertz", "thesis_harmonic", "Packing", "new_packing",
    "bidisperse_diameters", "box_side", "evaluate_forces", "velocity_verlet", "fire",
    "FireParams", "RelaxStatus", "NotConvergedError", "F_TH", "random_start", "compress",
    "switch_on_friction", "relax", "relax_damped", "step_strain", "shear_stress", "residual",
    "prepare", "rescale_to", "stress_tensor", "pressure", "load", "read_packing", "save",
    "write_lammps_data", "read_lammps_data", "write_lammps_dump", "read_lammps_dump", "write_gsd",
    "read_gsd", "InterchangeError", "analyze", "Analysis", "AnalysisError", "__version__",
]
