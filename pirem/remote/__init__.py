"""A plant over the network (docs/plant-protocol.md): protocol messages, the Zenoh client
(:class:`~pirem.remote.client.RemotePlant`) and, in :mod:`pirem.remote.server`, the served plant."""
from .client import PolicyTooSlow, RemotePlant, RemotePlantError

__all__ = ["RemotePlant", "RemotePlantError", "PolicyTooSlow"]
