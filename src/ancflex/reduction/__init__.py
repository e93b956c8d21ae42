"""Craig-Bampton component mode synthesis that keeps large rotation (seed eqs. 7-9).

``reduce(model, boundary=..., modes=...)`` returns a :class:`ReducedModel` with the same face
as :class:`ancflex.model.Model`, so the static, modal and dynamic solvers run it unchanged;
``ReducedModel.expand(e)`` maps reduced states back to full coordinates.
"""
from .craig_bampton import (
                            ComponentBasis,
                            FullOrderNonlinearForce,
                            ProjectionWarning,
                            ReducedModel,
                            reduce,
)
from .ecsw import ECSWForce, train_ecsw
from .enrichment import POD, Enrichment, LoadRitz, ModalDerivatives, ReferenceShape, TangentModes
from .tensors import ReducedTensorForce, TensorMemoryError
from .vector import (
                            NonlinearRitz,
                            VectorEnrichment,
                            VectorPOD,
                            VectorReducedModel,
                            VectorTangentModes,
                            load_snapshot_sets,
                            reduce_vector,
                            save_snapshot_set,
)

__all__ = [
                            "POD",
                            "ComponentBasis",
                            "ECSWForce",
                            "Enrichment",
                            "FullOrderNonlinearForce",
                            "LoadRitz",
                            "ModalDerivatives",
                            "NonlinearRitz",
                            "ProjectionWarning",
                            "ReducedModel",
                            "ReducedTensorForce",
                            "ReferenceShape",
                            "TangentModes",
                            "TensorMemoryError",
                            "VectorEnrichment",
                            "VectorPOD",
                            "VectorReducedModel",
                            "VectorTangentModes",
                            "load_snapshot_sets",
                            "reduce",
                            "reduce_vector",
                            "save_snapshot_set",
                            "train_ecsw",
]
