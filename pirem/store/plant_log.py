"""The message log of a served plant: one MCAP file holding its protocol messages unchanged.

Topic ``/plant/<verb>`` carries each request that is a valid message of its kind (without its
token), ``/plant/<verb>/reply`` every reply and ``/plant/<verb>/error`` every error reply, under
the protocol's schemas (``pirem.Plant*``, docs/plant-protocol.md).  The file is written under a
temporary name and renamed when closed.
"""
from __future__ import annotations

import json
import time
from pathlib import Path

from ..systems import plant_protocol as pr
from .writer import IterationWriter, _commit
from .schemas import StoreError

TMP_SUFFIX = ".tmp"


class PlantLog:
    """Writes the requests and replies a :class:`~pirem.remote.server.PlantServer` handles to ``path``."""

    def __init__(self, path: Path):
        self.path = Path(path)
        if self.path.suffix != ".mcap":
            raise StoreError(f"{self.path}: a plant log is an MCAP file (expected a .mcap suffix)")
        self._tmp = self.path.with_name(self.path.name + TMP_SUFFIX)
        self._stream = open(self._tmp, "wb")
        self._writer = IterationWriter(self._stream, None, time.time_ns())

    def record(self, verb: str, payload: bytes, reply: bytes, error: bool) -> None:
        """Log one handled request (when it is a valid message) and its reply."""
        model = pr.REQUESTS.get(verb)
        now = time.time_ns()
        if model is not None:
            try:
                request = pr.decode(model, payload)
            except pr.MalformedMessage:
                request = None
            if request is not None:
                self._writer.write(f"/plant/{verb}", pr.SCHEMA_OF[model],
                                   request.model_dump(mode="json", exclude={"token"}), now)
        if error:
            self._writer.write(f"/plant/{verb}/error", pr.SCHEMA_OF[pr.ErrorReply], json.loads(reply), now)
            return
        reply_model = pr.PlantInfo if verb == "info" else pr.Observation
        self._writer.write(f"/plant/{verb}/reply", pr.SCHEMA_OF[reply_model], json.loads(reply), now)

    def close(self) -> None:
        self._writer.close()
        _commit(self._stream, self._tmp, self.path)
