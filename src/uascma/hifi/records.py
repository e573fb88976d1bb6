"""The named records the flight's kernels take their state in (``typing.NamedTuple`` of arrays
and scalars).

A kernel of the flight reads a record's fields by name, once, at its start: the loop below is
the code it was when each field was an argument of its own, and numba passes a record as its
fields' values (the same machine code; ``benchmarks/bench_records.py`` measures the choice
against positional arguments, plain tuples and a jitclass: BENCHMARKS.md, "Kernel state as
named records"). A jitclass would cost less per call from Python but needs numba to build one,
and the flight's process runs the compiled entries without numba (:mod:`uascma.aot`); a named
tuple is a tuple, which an entry unboxes field by field, and a plain Python object for the
interpreted twins of the kernels. A signature names a record by its class and its fields'
types (:func:`uascma.aot.parse_signature`), so a field added, removed or of another type is a
different signature, never a silent shift of the arguments after it.

Array layouts are those of the kernels' docstrings (:mod:`uascma.hifi.vehicle.kernels`,
:mod:`uascma.hifi.diagnosis.imm_kernels`, :mod:`uascma.hifi.diagnosis.loop`,
:mod:`uascma.hifi.contingency.parachute_kernels`). This module imports nothing of the package:
the kernels' files run twice (compiled and as plain Python twins) and share these classes.
"""

from __future__ import annotations

from typing import Any, NamedTuple

Array = Any  # a NumPy array (float64 or int64, C-ordered, as the kernel's docstring says)


class Loop(NamedTuple):
    """The closed loop of :func:`uascma.hifi.vehicle.kernels.run_chunk`: vehicle state and
    controller state, the step, the vehicle (parameters, gains, rotors, mixer, the working,
    thrust, power and jam factors), the plan's reference, the wind, the battery (parameters,
    state, outputs), the height map, the tracking limits, the log and the running statistics,
    and the thrust accumulator of the fault detector."""

    x: Array
    integ: Array
    dt: float
    vp: Array
    cg: Array
    rotor_xy: Array
    rotor_yaw: Array
    mixer: Array
    working: Array
    thrust_scale: Array
    power_scale: Array
    jammed: Array
    ref: Array
    ref_dt: float
    ref_t0: float
    wind: Array
    wind_dt: float
    bp: Array
    bs: Array
    bo: Array
    hmap: Array
    hmap_x0: float
    hmap_y0: float
    hmap_res: float
    err_max_m: float
    done_tol_m: float
    log: Array
    log_every: int
    stats: Array
    thrust_acc: Array


class Gnc(NamedTuple):
    """What the GNC's command needs of the vehicle
    (:func:`uascma.hifi.vehicle.kernels.commanded_thrusts`): parameters, gains, mixer, the
    working rotors (1.0 / 0.0) and the rotors' geometry."""

    vp: Array
    cg: Array
    mixer: Array
    working: Array
    rotor_xy: Array
    rotor_yaw: Array


class Work(NamedTuple):
    """The work arrays of :func:`uascma.hifi.vehicle.kernels.run_steps`: ``s`` (13), ``w`` (n),
    ``r`` (3, 3), ``ds`` (5, 13), ``tau`` (3), ``wrench`` (4), ``fcmd`` (n), ``ref3`` (4, 3)."""

    s: Array
    w: Array
    r: Array
    ds: Array
    tau: Array
    wrench: Array
    fcmd: Array
    ref3: Array


class ImmFilter(NamedTuple):
    """The IMM's state (:func:`uascma.hifi.diagnosis.imm_kernels.imm_cycle`): ``x`` (M, 12),
    ``p`` (M, 12, 12), ``mu`` (M,), the transition matrix ``pi`` (M, M) and the mode masks, the
    previous measurement ``z_last`` (9), the declaration rule's counters ``dstate`` (int64),
    the log-likelihoods ``ll`` (M,) written by each step, and the steps a failure mode must be
    the MAP mode before it is declared."""

    x: Array
    p: Array
    mu: Array
    pi: Array
    mask: Array
    z_last: Array
    dstate: Array
    ll: Array
    confirm_steps: int


class ImmModel(NamedTuple):
    """The IMM's motion model: the forecast wind (3), mass, inverse inertia, allocation, drag,
    gravity and the step; scratch ``f``, ``g``, ``c`` of the model matrices; the noise
    diagonals and the measured state's indices."""

    wind: Array
    mass: float
    inv_j: Array
    alloc: Array
    drag: Array
    grav: float
    dt: float
    f: Array
    g: Array
    c: Array
    r_diag: Array
    q_diag: Array
    meas_index: Array


class Schedule(NamedTuple):
    """When the fault layer (:func:`uascma.hifi.diagnosis.loop.fault_segment`) acts, in GNC
    steps: the chunk, the EOD update, the IMM step, the Python hooks (0: none), and the time
    limit (s)."""

    chunk_steps: int
    eod_steps: int
    imm_steps: int
    py_steps: int
    t_limit: float


class Eod(NamedTuple):
    """The EOD update of the fault layer: the plan's predicted load (W, 1 Hz), its duration
    (s), the prediction's step and horizon (s), and the buffer of its 1 Hz rows."""

    load_1hz: Array
    plan_duration_s: float
    eod_step_s: float
    eod_horizon_s: float
    sec_buf: Array


class Sensor(NamedTuple):
    """The IMM's measurement: the noise's standard deviations (9), the standard-normal draws
    (N, 9), one row per filter step, and the buffer of the IMM's rows."""

    sigmas: Array
    noise: Array
    imm_buf: Array


class Spall(NamedTuple):
    """The bearing spall and the prognosis: the bearing vector, the spalled rotor (-1: none),
    the onset (s), the rotor's thrust coefficient, the friction power at the threshold, and
    the predicted rotor speed and thrust (1 Hz) of the plan."""

    br: Array
    spall_rotor: int
    spall_onset_s: float
    kt: float
    friction: float
    w_load: Array
    f_load: Array


class Epochs(NamedTuple):
    """The low-voltage event's time (s), the filter steps per decision epoch and the buffer of
    the epochs' rows."""

    lv_time_s: float
    steps_per_epoch: int
    ep_buf: Array


class Chute(NamedTuple):
    """A parachute descent's body: the body's drag coefficients (3, kg/m), the canopy's
    (kg/m), mass (kg), gravity (m/s^2) and the canopy's deployment delay (s)."""

    c_body: Array
    k_chute: float
    mass: float
    g: float
    delay_s: float


class Ground(NamedTuple):
    """A height-map raster (m) and its origin and resolution
    (:class:`uascma.hifi.vehicle.flight.HeightMap`)."""

    heights: Array
    x0: float
    y0: float
    res: float


class Track(NamedTuple):
    """Rows a descent writes: times (N,), positions and velocities (N, 3)."""

    ts: Array
    ps: Array
    vs: Array


class Lattice(NamedTuple):
    """The city planner's lattice for its compiled search
    (:mod:`uascma.hifi.world.lattice_kernels`): the inflated-fence raster (m), each lattice
    column's raster cell (``ix`` (nx,), ``iy`` (ny,), int64), the window's half-width ``k``
    (cells), the layers' altitudes ``zs`` (nz,) m, and each column's top (nx, ny) m (the
    maximum of the raster over its window) with ``known`` (nx, ny) int64 (1 once computed):
    node (i, j, k) is free when ``zs[k] >= top[i, j]``."""

    heights: Array
    ix: Array
    iy: Array
    k: int
    zs: Array
    top: Array
    known: Array


class Search(NamedTuple):
    """A compiled lattice search's work arrays, one entry per lattice node (C order of (i, j,
    k)), kept between queries: tentative distances ``dist`` (float64), ``stamp`` (int64:
    2 q while node is reached by query q, 2 q + 1 once settled, anything smaller untouched),
    the binary heap ``heap`` (int64, also where the path is written) and each node's place in
    it ``pos`` (int64)."""

    dist: Array
    stamp: Array
    heap: Array
    pos: Array
