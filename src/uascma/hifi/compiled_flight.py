"""The flight's compiled kernels: the bundle (:mod:`uascma.aot`) of the kernels a flight calls
from Python, built once into an extension module so that a flight's process need not import
numba.

``ENTRIES`` names each entry kernel and its one signature, the types a flight passes: float64
and int64 scalars (Python floats and ints), C-ordered arrays of them, and named records
of those (:mod:`uascma.hifi.records`: the kernels' state grouped, each field named and
typed). The parameters are
listed by name, and ``tests/hifi/test_compiled_flight.py`` checks the names against each
function and the types against what numba itself types for the command line's flights, so a new
call site or a changed argument cannot silently leave the compiled path (it would not be wrong,
only slower: a call whose types differ goes to numba). ``MODULES`` are the files the entries
are compiled from; their source is part of the build's key.
"""

from __future__ import annotations

from uascma import aot

NAME = "flight"
#: the cold-start notice's figure (:data:`uascma.jitcache.COMPILE_SECONDS`)
NOTICE = "fly"

MODULES = (
    "uascma.hifi.vehicle.kernels",
    "uascma.hifi.diagnosis.imm_kernels",
    "uascma.hifi.diagnosis.prognosis",
    "uascma.hifi.diagnosis.loop",
    "uascma.hifi.contingency.parachute_kernels",
    "uascma.hifi.world.lattice_kernels",
)

F, I = "float64", "int64"  # noqa: E741  (I: int64, as F: float64)
F1, F2, F3, I1 = "float64[::1]", "float64[:, ::1]", "float64[:, :, ::1]", "int64[::1]"
I2 = "int64[:, ::1]"

#: a parameter's type: a scalar's or an array's (``F``, ``F1``, ...), or a record, a
#: :mod:`uascma.hifi.records` class and its fields' names and types
Type = str | tuple[str, tuple[tuple[str, str], ...]]


def _record(name: str, *fields: tuple[str, str]) -> tuple[str, tuple[tuple[str, str], ...]]:
    return f"uascma.hifi.records.{name}", fields


LOOP = _record(
    "Loop", ("x", F1), ("integ", F1), ("dt", F), ("vp", F1), ("cg", F1), ("rotor_xy", F2),
    ("rotor_yaw", F1), ("mixer", F2), ("working", F1), ("thrust_scale", F1),
    ("power_scale", F1), ("jammed", F1), ("ref", F2), ("ref_dt", F), ("ref_t0", F),
    ("wind", F2), ("wind_dt", F), ("bp", F2), ("bs", F2), ("bo", F1), ("hmap", F2),
    ("hmap_x0", F), ("hmap_y0", F), ("hmap_res", F), ("err_max_m", F), ("done_tol_m", F),
    ("log", F2), ("log_every", I), ("stats", F1), ("thrust_acc", F1))
WORK = _record("Work", ("s", F1), ("w", F1), ("r", F2), ("ds", F2), ("tau", F1),
               ("wrench", F1), ("fcmd", F1), ("ref3", F2))
IMM_FILTER = _record("ImmFilter", ("x", F2), ("p", F3), ("mu", F1), ("pi", F2), ("mask", F2),
                     ("z_last", F1), ("dstate", I1), ("ll", F1), ("confirm_steps", I))
IMM_MODEL = _record("ImmModel", ("wind", F1), ("mass", F), ("inv_j", F1), ("alloc", F2),
                    ("drag", F1), ("grav", F), ("dt", F), ("f", F2), ("g", F2), ("c", F1),
                    ("r_diag", F1), ("q_diag", F1), ("meas_index", I1))

#: (module, kernel) -> (return type, ((parameter, type), ...))
PARAMETERS: dict[tuple[str, str], tuple[str, tuple[tuple[str, Type], ...]]] = {
    ("uascma.hifi.diagnosis.loop", "fault_segment"): (I, (
        ("loop", LOOP),
        ("sched", _record("Schedule", ("chunk_steps", I), ("eod_steps", I), ("imm_steps", I),
                          ("py_steps", I), ("t_limit", F))),
        ("eod", _record("Eod", ("load_1hz", F1), ("plan_duration_s", F), ("eod_step_s", F),
                        ("eod_horizon_s", F), ("sec_buf", F2))),
        ("fi", I1), ("ff", F1), ("filt", IMM_FILTER), ("model", IMM_MODEL),
        ("sensor", _record("Sensor", ("sigmas", F1), ("noise", F2), ("imm_buf", F2))),
        ("spall", _record("Spall", ("br", F1), ("spall_rotor", I), ("spall_onset_s", F),
                          ("kt", F), ("friction", F), ("w_load", F1), ("f_load", F1))),
        ("epochs", _record("Epochs", ("lv_time_s", F), ("steps_per_epoch", I),
                           ("ep_buf", F2))),
    )),
    ("uascma.hifi.vehicle.kernels", "predict_eod"): (F, (
        ("bp", F2), ("bs", F2), ("load_w", F1), ("dt_load", F), ("dt_pred", F),
        ("horizon_s", F),
    )),
    ("uascma.hifi.vehicle.kernels", "linear_filter_run"): ("none", (
        ("phi", F2), ("lq", F2), ("c", F1), ("x0", F1), ("noise", F2), ("out", F1),
    )),
    ("uascma.hifi.contingency.parachute_kernels", "descend"): (I, (
        ("p0", F1), ("v0", F1), ("wind", F1),
        ("chute", _record("Chute", ("c_body", F1), ("k_chute", F), ("mass", F), ("g", F),
                          ("delay_s", F))),
        ("dt", F), ("n_max", I),
        ("ground", _record("Ground", ("heights", F2), ("x0", F), ("y0", F), ("res", F))),
        ("track", _record("Track", ("ts", F1), ("ps", F2), ("vs", F2))),
    )),
    ("uascma.hifi.world.lattice_kernels", "shortest_path"): (I, (
        ("lat", _record("Lattice", ("heights", F2), ("ix", I1), ("iy", I1), ("k", I),
                        ("zs", F1), ("top", F2), ("known", I2))),
        ("work", _record("Search", ("dist", F1), ("stamp", I1), ("heap", I1), ("pos", I1))),
        ("nx", I), ("ny", I), ("nz", I), ("s", I), ("d", I), ("w_straight", F), ("w_diag", F),
        ("w_vert", F), ("bound", F), ("query", I),
    )),
}

#: the two largest callees of ``fault_segment``, as it calls them: a build compiles them into
#: numba's cache in two processes at once (two cores compile where the JIT used one) before it
#: compiles the entries, which then load them (BENCHMARKS.md, "Start-up and speed targets")
WARM_PARAMETERS: dict[tuple[str, str], tuple[str, tuple[tuple[str, Type], ...]]] = {
    ("uascma.hifi.vehicle.kernels", "run_steps"): (I, (
        ("loop", LOOP), ("step0", I), ("n_steps", I), ("log_i0", I), ("work", WORK),
    )),
    ("uascma.hifi.diagnosis.imm_kernels", "imm_cycle"): (I, (
        ("filt", IMM_FILTER), ("model", IMM_MODEL), ("u", F1), ("z", F1),
    )),
}


def type_text(t: Type) -> str:
    """A parameter's type as a signature writes it (:func:`uascma.aot.parse_signature`)."""
    if isinstance(t, str):
        return t
    return f"{t[0]}({', '.join(ft for _, ft in t[1])})"


def _signatures(table: dict) -> dict[tuple[str, str], str]:
    return {k: f"{ret}({', '.join(type_text(t) for _, t in params)})"
            for k, (ret, params) in table.items()}


#: (module, kernel) -> its signature, as numba writes it
ENTRIES = _signatures(PARAMETERS)
WARM = _signatures(WARM_PARAMETERS)

#: the decorator of the kernels of :data:`MODULES`
jit = aot.kernel_decorator(__name__)


def prebuild() -> None:
    """Start building this bundle in the background if it is wanted and not built
    (:func:`uascma.aot.prebuild`): a command calls it before the work it can do meanwhile."""
    aot.prebuild(__name__)
