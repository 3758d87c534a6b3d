"""Plants: the interface (base: Plant, Reading, TrueState, PlantLimits, SensorSpec; Simulated, the
close() and context manager a simulator shares with a bench), the virtual rig (rig), the paper's
state-space model with its noise (paper), the identification protocol on any
plant (identification), the serial bench's line protocol (protocol: the codec shared by the bench
client and the emulator, docs/bench_protocol.md), the serial bench (bench: SerialBench) and the
rig behind the protocol over TCP (emulator).

``open_plant(spec)`` turns one word or URL into a plant, so a notebook switches from the virtual
rig to a real bench by one line at its top::

    PLANT = "rig"        # "rig", "paper", "emulator", or a bench: "/dev/ttyACM0", "socket://HOST:PORT"
    plant = open_plant(PLANT)
"""

from __future__ import annotations

KINDS = ("rig", "paper", "emulator")


def _is_port(spec: str) -> bool:
    s = spec.strip()
    return "://" in s or s.startswith("/dev/") or s.upper().startswith("COM") or s.startswith("\\\\.\\")


def open_plant(spec: str = "rig", *, seed: int = 0, Ts: float | None = None, params=None, **bench):
    """A plant from one word or a bench's URL.

    Parameters
    ----------
    spec : str
        ``"rig"``: the virtual rig, ``Rig(params, seed, Ts)``; ``"paper"``: the paper's SGPI model
        with its noise, ``PaperPlant(seed=seed)`` (its Ts is the model's 0.1 s); ``"emulator"``:
        the rig behind the bench protocol, an in-process TCP emulator on 127.0.0.1 and a
        SerialBench connected to it (closing the bench stops the emulator); a port or URL
        (``/dev/ttyACM0``, ``COM3``, ``socket://HOST:PORT``, anything pyserial opens): a
        SerialBench.
    seed : int
        Noise seed of the rig, the paper model or the emulator (a real bench ignores it).
    Ts : float, optional
        Sampling period [s]: the rig's (default 0.1 s), the emulator's (whole ms, default 0.1 s),
        a bench's (default its shortest period); not accepted for "paper".
    params : sma_lab.plants.rig.RigParams, optional
        The rig of "rig" and "emulator" (default the course's default rig).
    **bench
        Further keywords of SerialBench for a bench or the emulator (``F_load_N``, ``l_s0_m``,
        ``log``, ``pace``, ``timeout_s``, ...); for the emulator also ``faults``, ``T_max``,
        ``watchdog_ms`` of EmulatorServer.

    Returns
    -------
    Plant
        Rig, PaperPlant or sma_lab.plants.bench.SerialBench (close it, or use it in a ``with``
        block, to release the port; its current is turned off either way).
    """
    if not isinstance(spec, str) or not spec.strip():
        raise ValueError(f"spec must be one of {', '.join(KINDS)} or a bench's port/URL, got {spec!r}")
    key = spec.strip().lower()
    if key in ("rig", "paper") and bench:
        raise ValueError(f"open_plant({spec!r}) takes no bench options, got {', '.join(sorted(bench))}")
    if key == "rig":
        from .rig import DEFAULT_RIG, Rig

        return Rig(DEFAULT_RIG if params is None else params, seed=seed, Ts=0.1 if Ts is None else Ts)
    if key == "paper":
        from .paper import PaperPlant

        if Ts is not None or params is not None:
            raise ValueError("open_plant('paper'): the paper's model has its own Ts and parameters")
        return PaperPlant(seed=seed)
    if key == "emulator":
        from .bench import SerialBench
        from .emulator import EmulatorServer
        from .rig import DEFAULT_RIG

        server_kw = {k: bench.pop(k) for k in ("faults", "T_max", "watchdog_ms") if k in bench}
        server = EmulatorServer("127.0.0.1", 0, DEFAULT_RIG if params is None else params, seed=seed,
                                Ts=0.1 if Ts is None else Ts, **server_kw).start()
        try:
            plant = SerialBench(server.url, **bench)
        except BaseException:
            server.stop()
            raise
        plant._link.closers.append(server.stop)
        plant.emulator = server
        return plant
    if _is_port(spec):
        from .bench import SerialBench

        if params is not None:
            raise ValueError("open_plant(URL): a bench has no RigParams; its limits come from its ID? reply")
        return SerialBench(spec.strip(), Ts=Ts, **bench)
    raise ValueError(f"spec must be one of {', '.join(KINDS)} or a bench's port/URL "
                     f"(/dev/ttyACM0, COM3, socket://HOST:PORT), got {spec!r}")
