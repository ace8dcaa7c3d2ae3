"""What the DEM workers share: their pipes, their lifetime, their request loop.

Imported by the worker scripts (yade_worker.py under Debian's python3,
liggghts_worker.py under hmpnm's), which put this folder on sys.path: it
needs only the standard library, numpy and the framing module beside it.
"""

import math
import os
import sys
import time
import traceback

import _frames
import numpy as np


def take_stdout():
    """The reply channel is the real stdout; fd 1 then goes to stderr, so nothing
    the engine prints (from Python or C/C++) can corrupt it.  Returns
    (reply, requests) binary files."""
    reply = os.fdopen(os.dup(1), "wb", buffering=0)
    os.dup2(2, 1)
    sys.stdout = sys.stderr
    requests = os.fdopen(os.dup(0), "rb", buffering=0)
    return reply, requests


def die_with_parent():
    """End this process when the hmpnm process that started it ends (Linux)."""
    try:
        import ctypes
        import signal

        ctypes.CDLL("libc.so.6").prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except OSError:  # pragma: no cover - not Linux
        pass


#: Checks (of 200 steps each) over which a ratio that fell by less than 10 % has
#: stopped falling.  (At 25, S48 on the random 400-grain pack, every 25 events, was
#: called stalled in LIGGGHTS at event 150 with its ratio at 5.0e-4 after 16 200
#: steps; with 200 it settles to 1e-5 at every solve and ends within 0.03 % of
#: contact's max |u|.)
STALL_WINDOW = 200


def stalls(history, tol, window=STALL_WINDOW):
    """The unbalanced ratio has stopped falling: over the last ``window`` checks it
    is still far above ``tol`` and its best value improved by less than 10 %
    (an integration that oscillates instead of relaxing)."""
    if len(history) < 2 * window or history[-1] < 10 * tol:
        return False
    return min(history[-window:]) > 0.9 * min(history[-2 * window : -window])


def relax_loop(advance, measure, tol, limit, max_steps, check_every, min_steps, blow_force):
    """Advance a scene in chunks of ``check_every`` steps until the mean unbalanced
    ratio is below ``tol`` and the largest free-DOF residual below ``limit`` (N),
    at least ``min_steps`` and at most ``max_steps`` steps.

    ``advance(k)`` runs k steps and returns False if the scene broke (grains
    lost); ``measure()`` returns (ratio, max residual N, ...) of the current
    state.  A non-finite ratio or a residual above ``blow_force`` is a blow-up;
    a ratio that stops falling (:func:`stalls`) ends the loop too.
    Returns {"steps", "blown", "stalled", "converged", "last"} with the last
    measurement under "last"."""
    last = measure()
    steps = 0
    blown = stalled = False
    history = []
    while (last[0] >= tol or last[1] >= limit or steps < min_steps) and steps < max_steps:
        k = min(check_every, max_steps - steps)
        intact = advance(k)
        steps += k
        if not intact:
            blown = True
            break
        last = measure()
        if not math.isfinite(last[0]) or last[1] > blow_force:
            blown = True
            break
        history.append(last[0])
        if stalls(history, tol) and steps >= min_steps:
            stalled = True
            break
    converged = bool(last[0] < tol and last[1] < limit)
    return {
        "steps": steps,
        "blown": blown,
        "stalled": stalled,
        "converged": converged,
        "last": last,
    }


def relax_reply(run, t0, pos, prev, pairs, lattice, kinetic, max_overlap, total_steps):
    """The "relax" reply (header, arrays) of a finished :func:`relax_loop` ``run``:
    convergence, energy, and the contacts lost and gained against the initial ones
    (``pairs`` now, ``lattice`` at build, the pack's overlapping pairs; both sets of
    sorted index pairs)."""
    now = set(pairs)
    lost = sorted(lattice - now)
    gained = sorted(now - lattice)
    header = {
        "steps": run["steps"],
        "ratio": run["last"][0],
        "max_residual_N": run["last"][1],
        "converged": run["converged"],
        "blown_up": run["blown"] or not np.all(np.isfinite(pos)),
        "stalled": run["stalled"],
        "kinetic_energy_J": float(kinetic),
        "wall_s": time.time() - t0,
        "contacts": len(pairs),
        "lattice_contacts": len(lattice),
        "lost": len(lost),
        "gained": len(gained),
        "max_jump_m": float(np.linalg.norm(pos - prev, axis=1).max()),
        "max_overlap_m": float(max_overlap),
        "total_steps": total_steps,
    }
    arrays = {
        "pos": pos,
        "lost_pairs": np.array(lost, dtype=np.int64).reshape(-1, 2),
        "gained_pairs": np.array(gained, dtype=np.int64).reshape(-1, 2),
    }
    return header, arrays


def serve(name, reply, requests, build, ready, extra=None):
    """Answer requests until the client closes its end or sends "close".

    ``build(header, arrays)`` makes the scene and returns (scene, fields, arrays)
    for the reply; the scene then answers "set_forces" (``set_forces(F)``) and
    "relax" (``relax(tol, load_tol, max_steps, check_every, min_steps)`` →
    (fields, arrays)), and "close" calls its ``close()``.  ``extra`` maps more
    command names to ``f(scene, header)``.  An exception goes back to the client
    and the loop goes on.  Returns the process exit code.
    """
    extra = extra or {}
    scene = None

    def send(header, arrays=None):
        reply.write(_frames.encode(header, arrays))

    def handle(cmd, header, arrays):
        nonlocal scene
        if cmd == "ping":
            return {"pid": os.getpid()}, None
        if cmd == "build":
            if scene is not None:
                raise RuntimeError("one scene per worker")
            scene, fields, out_arrays = build(header, arrays)
            return fields, out_arrays
        if cmd == "close":
            if scene is not None:
                scene.close()
            return {}, None
        if scene is None:
            raise RuntimeError("build the scene first")
        if cmd == "set_forces":
            scene.set_forces(arrays["F"])
            return {}, None
        if cmd == "relax":
            return scene.relax(
                header["tol"],
                header["load_tol"],
                int(header["max_steps"]),
                int(header["check_every"]),
                int(header.get("min_steps", 0)),
            )
        if cmd in extra:
            extra[cmd](scene, header)
            return {}, None
        raise ValueError(f"unknown command {cmd!r}")

    send({"ok": True, "ready": True, "pid": os.getpid(), **ready})
    while True:
        try:
            msg = _frames.read_frame_blocking(requests)
        except (EOFError, ValueError) as exc:
            print(f"hmpnm {name} worker: broken request stream: {exc!r}", file=sys.stderr)
            return 3
        if msg is None:
            return 0
        header, arrays = msg
        cmd, rid = header.get("cmd"), header.get("id")
        try:
            out, out_arrays = handle(cmd, header, arrays)
            send(dict(out, ok=True, id=rid), out_arrays)
            if cmd == "close":
                return 0
        except Exception as exc:  # reported to the client, which raises
            send(
                {
                    "ok": False,
                    "id": rid,
                    "error": f"{type(exc).__name__}: {exc}",
                    "traceback": traceback.format_exc(),
                }
            )
