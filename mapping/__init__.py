"""merrow.mapping: OctoMap occupancy, frontiers, dense view, collision world, metrics."""

from merrow.mapping.collision import CollisionSettings, CollisionWorld
from merrow.mapping.dense_view import DenseView, RayCastResult, VoxelState
from merrow.mapping.frontier import FrontierCluster, FrontierSettings
from merrow.mapping.metrics import MapMetrics, map_metrics
from merrow.mapping.occupancy import InsertResult, MapFileError, MapSettings, OccupancyMap

__all__ = [
    "CollisionSettings",
    "CollisionWorld",
    "DenseView",
    "FrontierCluster",
    "FrontierSettings",
    "InsertResult",
    "MapFileError",
    "MapMetrics",
    "MapSettings",
    "OccupancyMap",
    "RayCastResult",
    "VoxelState",
    "map_metrics",
]
