"""``pirem plant serve``: one of pirem's plants served over the plant protocol (docs/plant-protocol.md).

``cli.main`` registers the sub-app defined here; the consoles and exit codes come from
:mod:`cli.common`.
"""
from __future__ import annotations

import re
import signal
import socket
from pathlib import Path
from typing import Optional

import typer

from cli.common import InputError, err, exit_codes, out

plant_app = typer.Typer(add_completion=False, no_args_is_help=True, rich_markup_mode=None,
                        help="Serve a plant over the network (docs/plant-protocol.md).")

#: A Zenoh endpoint the server can listen on.
ENDPOINT = re.compile(r"^(tcp|udp|tls|quic)/[^\s\"]+:[0-9]{1,5}$")


def free_endpoint() -> str:
    """``tcp/127.0.0.1:PORT`` with a port that is free now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


def _stop_on_signal(signum, frame) -> None:
    """The first SIGTERM or Ctrl-C stops serving; later ones are ignored, so the shutdown (the
    log's closing) runs whole."""
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    raise KeyboardInterrupt


@plant_app.command()
def serve(
    spec_path: Path = typer.Argument(..., metavar="SPEC", help="Experiment YAML whose plant is served."),
    listen: Optional[str] = typer.Option(None, "--listen", metavar="ADDRESS",
                                         help="Zenoh endpoint, e.g. tcp/127.0.0.1:7447 (default: the spec's "
                                              "system.remote.address, else a free localhost port)."),
    realtime: bool = typer.Option(True, "--realtime/--no-realtime", help="Pace the steps at the control period."),
    token: Optional[str] = typer.Option(None, "--token", metavar="T", envvar="PIREM_PLANT_TOKEN",
                                        help="Shared token every request must carry (required off loopback)."),
    tilt_max_deg: float = typer.Option(20.0, "--max-tilt-deg", metavar="DEG", min=0.0,
                                       help="Ball and plate: the commanded tilt is kept within +-DEG."),
    silence_timeout_s: float = typer.Option(1.0, "--silence-timeout", metavar="S", min=0.0,
                                            help="Paced: a command later than S seconds ends the episode."),
    record: Optional[Path] = typer.Option(None, "--record", metavar="FILE",
                                          help="Log every request and reply to this MCAP file."),
) -> None:
    """Serve SPEC's plant; the first line printed is ``serving on ADDRESS``; Ctrl-C stops."""
    import zenoh

    from pirem.systems.plant_protocol import served_system
    from pirem.remote.server import PlantServer, PlantService, endpoint_is_loopback, limits_for
    from pirem.spec import load_spec
    from pirem.store.plant_log import PlantLog
    from pirem.systems import make_system

    with exit_codes():
        spec = load_spec(spec_path)
        remote = spec.system.remote
        address = listen or (remote.address if remote is not None else free_endpoint())
        if not ENDPOINT.match(address):
            raise InputError([f"--listen {address}: expected a Zenoh endpoint such as tcp/127.0.0.1:7447"])
        token = token or (remote.token if remote is not None else "")
        if not endpoint_is_loopback(address) and not token:
            raise InputError([f"--listen {address} is not a loopback address: give a shared --token "
                              "(or set PIREM_PLANT_TOKEN)"])
        if record is not None and (record.suffix != ".mcap" or not record.parent.is_dir()):
            raise InputError([f"--record {record}: expected a .mcap file in an existing folder"])
        embedded = spec.model_copy(update={"system": spec.system.model_copy(update={"remote": None})})
        plant, _ = make_system(embedded, compensate_delay=False)   # a client predicts on its side

        def episode_ended(e: dict) -> None:
            out.print(f"episode {e['episode']}: {e['steps']} steps, {e['late']} late, {e['clipped']} clipped "
                      f"({e['ended']})")

        service = PlantService(plant, served_system(spec), limits_for(spec, tilt_max_deg), realtime, token,
                               silence_timeout_s, episode_ended)
        log = PlantLog(record) if record is not None else None
        server = PlantServer(service, address, log.record if log is not None else None)
        try:
            server.start()
        except zenoh.ZError as e:  # the endpoint cannot be bound (in use, no such address)
            service.close()
            if log is not None:
                log.close()
            raise InputError([f"--listen {address}: cannot listen there ({e})"]) from None
        out.print(f"serving on {address}")
        signal.signal(signal.SIGTERM, _stop_on_signal)
        signal.signal(signal.SIGINT, _stop_on_signal)
        try:
            server.wait()
        except KeyboardInterrupt:
            pass
        finally:
            server.stop()
            if log is not None:
                log.close()
                out.print(f"wrote {record}")
            c = service.counts
            err.print(f"served {c.episodes} episodes, {c.steps} steps: {c.late} late commands, {c.clipped} clipped, "
                      f"{c.rejected} rejected requests, {c.overruns} plant overruns")
        if server.failure is not None:
            raise RuntimeError(f"serving stopped: {server.failure}")
