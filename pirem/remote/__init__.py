"""The served plant (docs/plant-protocol.md): any of pirem's plants behind the plant protocol
(:mod:`pirem.remote.server`).  Its messages (:mod:`pirem.systems.plant_protocol`) and the client
(:class:`pirem.systems.RemotePlant`) sit with the plants, where ``make_system`` reaches them."""
