"""MCAP run store: a run folder of JSON messages with jsonschema schemas (docs/architecture.md)."""
from .foxglove import BallPlateScene, frame_transform, scene_update
from .gp import gp_snapshot_of, load_gp
from .reader import Message, RunReader
from .schemas import StoreError, schema_names
from .writer import IterationWriter, RunWriter

__all__ = ["BallPlateScene", "IterationWriter", "Message", "RunReader", "RunWriter", "StoreError",
           "frame_transform", "gp_snapshot_of", "load_gp", "scene_update", "schema_names"]
