"""Layout optimisation: body model, perceptual data, inverse mapping, optimised layouts.

Modules: :mod:`.body` (parametric torso and mesh bodies, the paper's initial 46-actuator
grid), :mod:`.dataset` (the study's data-set schema), :mod:`.synthetic` (simulated
participants), :mod:`.mapping` (the inverse-mapping MLP, torch imported lazily),
:mod:`.optimize` (the 32-direction layout, chains and addresses), :mod:`.evaluate`
(coverage), :mod:`.plot` (figures) and :mod:`.cli` (``aerohaptix layout``).

Only the light modules are imported here; torch and trimesh load on first use.
"""

from aerohaptix.layoutopt.body import (
    Body,
    BodyError,
    InitialGrid,
    MeshBody,
    ParametricBody,
    body_from_dict,
    geometric_direction,
    initial_grid,
    load_body_mesh,
)
from aerohaptix.layoutopt.dataset import (
    COLUMNS,
    DatasetError,
    append_row,
    mean_spreads,
    read_dataset,
    summarize,
    validate,
    write_dataset,
)
from aerohaptix.layoutopt.evaluate import (
    CoverageResult,
    DataPerception,
    coverage,
    data_perceivers,
    sphere_directions,
)
from aerohaptix.layoutopt.mapping import (
    MappingConfig,
    MappingError,
    MappingModel,
    fit_mapping,
    load_model,
    total_variation,
)
from aerohaptix.layoutopt.optimize import (
    OptimizedLayout,
    assign_chains,
    grid_layout,
    optimize_layout,
    paper_directions,
)
from aerohaptix.layoutopt.synthetic import (
    PopulationModel,
    SyntheticParticipant,
    make_participants,
    synthesize_dataset,
)

__all__ = [
    "COLUMNS",
    "Body",
    "BodyError",
    "CoverageResult",
    "DataPerception",
    "DatasetError",
    "InitialGrid",
    "MappingConfig",
    "MappingError",
    "MappingModel",
    "MeshBody",
    "OptimizedLayout",
    "ParametricBody",
    "PopulationModel",
    "SyntheticParticipant",
    "append_row",
    "assign_chains",
    "body_from_dict",
    "coverage",
    "data_perceivers",
    "fit_mapping",
    "geometric_direction",
    "grid_layout",
    "initial_grid",
    "load_body_mesh",
    "load_model",
    "make_participants",
    "mean_spreads",
    "optimize_layout",
    "paper_directions",
    "read_dataset",
    "sphere_directions",
    "summarize",
    "synthesize_dataset",
    "total_variation",
    "validate",
    "write_dataset",
]
