"""The fault layer inside the compiled flight loop.

:func:`fault_segment` (numba) flies the closed loop of :func:`uascma.hifi.vehicle.kernels.run_chunk`
and, at their instants, does what the Python hooks of the reference path do between chunks:
the EOD update and its 1 Hz row (``FlightSim.update_eod``), and everything of
:class:`uascma.hifi.diagnosis.faults.FaultMonitor` - the spall grows at the faulty rotor's load and
seizes
it at the threshold, the IMM steps on the simulated measurement and the thrusts of the GNC's
motor model (:func:`uascma.hifi.diagnosis.imm_kernels.imm_cycle`), and every decision epoch
the prognosis (t_RUL, motor margin) and the epoch's margins are recorded. It returns to
Python only when Python must act (``RET_*``): a Python hook is due (the CMA's 1 Hz decision),
the IMM has declared a failure (the quadrotor reconfiguration), the low-voltage event is due,
a buffer needs room, the flight ended or its time limit is reached.

:class:`CompiledFaultLayer` is the Python side: it holds the arrays, turns what the kernel
recorded into the monitor's logs and its observer's epochs (the same rows and
:class:`uascma.hifi.diagnosis.epochs.Epoch` records, in the same order, as the reference path),
and drives :meth:`uascma.hifi.vehicle.flight.FlightSim.steps` when the monitor runs compiled. The
reference path (the monitor as a Python hook every 0.05 s) stays selectable:
``FaultMonitor(monitor_as_hook=True)``, ``prepare_fault_flight(monitor_as_hook=True)``.
"""

from __future__ import annotations

import math
from collections.abc import Generator

import numpy as np

from uascma.aot import drop_stale_cache
from uascma.hifi.compiled_flight import jit as _njit
from uascma.hifi.diagnosis import imm_kernels as IK
from uascma.hifi.diagnosis import prognosis as PG
from uascma.hifi.diagnosis.epochs import MOTOR_HEALTH, Epoch
from uascma.hifi.diagnosis.imm import IMM, MEAS_INDEX, RotorFailureModel
from uascma.hifi.records import (
    Eod,
    Epochs,
    ImmFilter,
    ImmModel,
    Schedule,
    Sensor,
    Spall,
    Work,
)
from uascma.hifi.vehicle import kernels as K
from uascma.hifi.vehicle.flight import new_log

# ---- why fault_segment returned ----
RET_STATUS = 1  # the closed loop ended the flight (status in FI_STATUS)
RET_LIMIT = 2  # the time limit is reached
RET_BUFFER = 3  # a buffer (log, rows, noise) needs room
RET_DECLARED = 4  # the IMM declared a failure: Python reconfigures, then resumes at phase 1
RET_LV = 5  # the low-voltage event is due: Python injects it, then resumes at phase 2
RET_HOOKS = 6  # Python hooks are due at this instant

# ---- integer state (fi) ----
FI_PHASE = 0  # where the next call resumes: 0 the next chunk, 1 the LV check, 2 the epoch
FI_STATUS = 1  # run_chunk's exit code
FI_STARTED = 2  # the IMM has its initial state
FI_N = 3  # monitor calls so far
FI_SPALL = 4  # 0 no spall yet, 1 growing, 2 jammed
FI_JAM_STEP = 5  # GNC step of the jam (-1: none)
FI_DECL_STEP = 6  # GNC step of the IMM's declaration (-1: none)
FI_LV_DONE = 7
FI_NOISE = 8  # next row of the sensor-noise block
FI_IMM_N = 9  # rows in the IMM log buffer
FI_EP_N = 10  # rows in the epoch buffer
FI_SEC_N = 11  # rows in the 1 Hz (EOD) buffer
FI_STEP = 12  # GNC step reached
FI_LEN = 13

# ---- float state (ff) ----
FF_SPALL_M = 0
FF_T_EOD = 1
FF_T_REM = 2
FF_RM = 3
FF_T_RUL = 4
FF_MM = 5
FF_LEN = 6

# ---- epoch rows ----
EP_STEP = 0
EP_SPALL = 1
EP_T_RUL = 2
EP_MM = 3
EP_RM = 4
EP_T_EOD = 5
EP_T_REM = 6
EP_MH = 7  # 0 NF, 1 SF, 2 JF
EP_CUR = 8  # n motor currents follow

MH_NAMES = MOTOR_HEALTH  # EP_MH indexes it


@_njit(cache=True, nogil=True)
def _wrap(a: float) -> float:
    return (a + np.pi) % (2.0 * np.pi) - np.pi


# numba's cache of fault_segment carries the machine code of its callees' files: flushed when
# one of them is newer (aot.drop_stale_cache)
@_njit(cache=True, nogil=True, on_dispatcher=lambda d: drop_stale_cache(d, K, IK, PG))
def fault_segment(loop, sched, eod, fi, ff, filt, model, sensor, spall, epochs) -> int:
    """Fly until Python must act; returns a ``RET_*`` code (see the module docstring).

    Array layouts are those of :func:`uascma.hifi.vehicle.kernels.run_chunk` (the loop) and
    :func:`uascma.hifi.diagnosis.imm_kernels.imm_cycle` (the IMM); ``fi`` / ``ff`` hold the
    layer's state (``FI_*``, ``FF_*``); ``sec_buf``, ``imm_buf``, ``ep_buf`` receive the 1 Hz
    EOD rows, the IMM rows and the epoch rows (``EP_*``); ``noise`` (N, 9) the standard-normal
    draws of the sensor stream, one row per filter step.

    The arrays and settings come in records (:mod:`uascma.hifi.records`): ``loop`` the closed
    loop (``Loop``), ``sched`` the scheduling (``Schedule``), ``eod`` the EOD update (``Eod``),
    ``filt`` and ``model`` the IMM (``ImmFilter``, ``ImmModel``), ``sensor`` the measurement
    noise and the IMM rows (``Sensor``), ``spall`` the spall and the prognosis (``Spall``),
    ``epochs`` the low-voltage event and the epochs (``Epochs``). They are unpacked first: the
    code below is the code it was with one argument each.
    """
    x, dt, vp, rotor_xy, working, power_scale, jammed, ref_t0 = (
        loop.x, loop.dt, loop.vp, loop.rotor_xy, loop.working, loop.power_scale, loop.jammed,
        loop.ref_t0)
    bp, bs, bo, log, log_every, stats, thrust_acc = (
        loop.bp, loop.bs, loop.bo, loop.log, loop.log_every, loop.stats, loop.thrust_acc)
    chunk_steps, eod_steps, imm_steps, py_steps, t_limit = sched
    load_1hz, plan_duration_s, eod_step_s, eod_horizon_s, sec_buf = eod
    ix, imu, idstate = filt.x, filt.mu, filt.dstate
    imm_dt = model.dt
    sigmas, noise, imm_buf = sensor
    br, spall_rotor, spall_onset_s, kt, friction, w_load, f_load = spall
    lv_time_s, steps_per_epoch, ep_buf = epochs
    n = rotor_xy.shape[0]
    m = ix.shape[0]
    nl = load_1hz.shape[0]
    nwl = w_load.shape[0]
    z = np.zeros(9)
    u = np.zeros(n)
    eul = np.zeros(3)
    w_s = np.zeros(13)
    w_w = np.zeros(n)
    w_r = np.zeros((3, 3))
    w_ds = np.zeros((5, 13))
    w_tau = np.zeros(3)
    w_wrench = np.zeros(4)
    w_fcmd = np.zeros(n)
    w_ref3 = np.zeros((4, 3))
    work = Work(w_s, w_w, w_r, w_ds, w_tau, w_wrench, w_fcmd, w_ref3)
    while True:
        phase = fi[FI_PHASE]
        step = fi[FI_STEP]
        t = step * dt
        if phase == 0:
            if t >= t_limit - 1e-9:
                return RET_LIMIT
            if (int(stats[1]) + chunk_steps // log_every + 2 >= log.shape[0]
                    or fi[FI_SEC_N] + 1 >= sec_buf.shape[0]
                    or fi[FI_IMM_N] + 1 >= imm_buf.shape[0]
                    or fi[FI_EP_N] + 1 >= ep_buf.shape[0]
                    or fi[FI_NOISE] >= noise.shape[0]):
                return RET_BUFFER
            status = K.run_steps(loop, step, chunk_steps, int(stats[1]), work)
            step = int(stats[2])
            fi[FI_STEP] = step
            t = step * dt
            if status != K.ST_RUNNING:
                fi[FI_STATUS] = status
                return RET_STATUS
            # ---- EOD, t_remaining and RM (FlightSim.update_eod) ----
            if step % eod_steps == 0:
                plan_t = t - ref_t0
                k = int(max(plan_t, 0.0))
                k = min(k, nl - 1)
                t_eod = K.predict_eod(bp, bs, load_1hz[k:], 1.0, eod_step_s, eod_horizon_s)
                t_rem = max(plan_duration_s - plan_t, 0.0)
                rm = -np.inf if t_eod <= 0.0 else 1.0 - t_rem / t_eod
                ff[FF_T_EOD] = t_eod
                ff[FF_T_REM] = t_rem
                ff[FF_RM] = rm
                r = fi[FI_SEC_N]
                soc = 0.0
                for j in range(bp.shape[0]):
                    soc += bp[j, K.BP_SOC0] - bs[j, 0] / bp[j, K.BP_Q]
                nw = 0.0
                for i in range(n):
                    nw += working[i]
                sec_buf[r, 0] = t
                sec_buf[r, 1] = t_eod
                sec_buf[r, 2] = t_rem
                sec_buf[r, 3] = rm
                sec_buf[r, 4] = bo[K.BO_V]
                sec_buf[r, 5] = bo[K.BO_I]
                sec_buf[r, 6] = soc / bp.shape[0]
                sec_buf[r, 7] = nw
                fi[FI_SEC_N] = r + 1
            if step % imm_steps != 0:
                phase = 3
            else:
                # ---- the monitor: 1. spall growth and jam ----
                if fi[FI_STARTED] == 0:
                    IK.quat_to_euler_kernel(x[6], x[7], x[8], x[9], eul)
                    for j in range(m):
                        for a in range(6):
                            ix[j, a] = x[a]
                        for a in range(3):
                            ix[j, 6 + a] = eul[a]
                            ix[j, 9 + a] = x[10 + a]
                    fi[FI_STARTED] = 1
                if spall_rotor >= 0 and fi[FI_SPALL] != 2:
                    sk = spall_rotor
                    if fi[FI_SPALL] == 0:
                        if not t + 1e-9 < spall_onset_s:
                            fi[FI_SPALL] = 1
                            ff[FF_SPALL_M] = br[PG.BR_A0]
                    else:
                        w = x[13 + sk]
                        a_new = PG.spall_step(br, ff[FF_SPALL_M], w, kt * w * w, imm_dt)
                        ff[FF_SPALL_M] = a_new
                        if a_new >= br[PG.BR_AC]:
                            fi[FI_SPALL] = 2
                            fi[FI_JAM_STEP] = step
                            jammed[sk] = 1.0
                    if fi[FI_SPALL] == 1:
                        power_scale[sk] = 1.0 + friction * (ff[FF_SPALL_M] / br[PG.BR_AC])
                # ---- 2. the IMM on this step's measurement ----
                IK.quat_to_euler_kernel(x[6], x[7], x[8], x[9], eul)
                r = fi[FI_NOISE]
                for a in range(3):
                    z[a] = x[a]
                    z[3 + a] = eul[a]
                    z[6 + a] = x[10 + a]
                for a in range(9):
                    z[a] += sigmas[a] * noise[r, a]
                z[5] = _wrap(z[5])
                fi[FI_NOISE] = r + 1
                for i in range(n):
                    u[i] = thrust_acc[i] / thrust_acc[n]
                for i in range(n + 1):
                    thrust_acc[i] = 0.0
                kmap = IK.imm_cycle(filt, model, u, z)
                r = fi[FI_IMM_N]
                imm_buf[r, 0] = step
                imm_buf[r, 1] = kmap
                for j in range(m):
                    imm_buf[r, 2 + j] = imu[j]
                fi[FI_IMM_N] = r + 1
                if idstate[IK.DS_DECLARED] != 0 and fi[FI_DECL_STEP] < 0:
                    fi[FI_DECL_STEP] = step
                    fi[FI_PHASE] = 1
                    return RET_DECLARED
                phase = 1
        if phase == 1:
            # ---- 3. the sudden low-voltage event ----
            if fi[FI_LV_DONE] == 0 and t + 1e-9 >= lv_time_s:
                fi[FI_PHASE] = 2
                return RET_LV
            phase = 2
        if phase == 2:
            # ---- 4. the MDP epoch: prognosis, margins, motor currents ----
            fi[FI_N] += 1
            if fi[FI_N] % steps_per_epoch == 0:
                if spall_rotor < 0 or fi[FI_SPALL] == 0:
                    t_rul = br[PG.BR_RUL]
                    mh = 0
                    spall_m = 0.0
                else:
                    if fi[FI_SPALL] == 2:
                        t_rul = 0.0
                    else:
                        k = int(max(t - ref_t0, 0.0))
                        k = min(k, nwl - 1)
                        t_rul = PG.time_to_jam_s(br, ff[FF_SPALL_M], w_load[k:], f_load[k:],
                                                 1.0, br[PG.BR_RUL])
                    mh = 1
                    spall_m = ff[FF_SPALL_M]
                if fi[FI_DECL_STEP] >= 0:
                    mh = 2
                    t_rul = 0.0
                t_rem = ff[FF_T_REM] if math.isfinite(ff[FF_T_REM]) else plan_duration_s
                mm = -np.inf if t_rul <= 0.0 else 1.0 - t_rem / t_rul
                ff[FF_T_RUL] = t_rul
                ff[FF_MM] = mm
                rm = ff[FF_RM]
                if not (math.isfinite(rm) or rm == -np.inf):
                    rm = 1.0
                r = fi[FI_EP_N]
                ep_buf[r, EP_STEP] = step
                ep_buf[r, EP_SPALL] = spall_m
                ep_buf[r, EP_T_RUL] = t_rul
                ep_buf[r, EP_MM] = mm
                ep_buf[r, EP_RM] = rm
                ep_buf[r, EP_T_EOD] = ff[FF_T_EOD]
                ep_buf[r, EP_T_REM] = t_rem
                ep_buf[r, EP_MH] = mh
                v = max(bo[K.BO_V], 1e-6)
                for i in range(n):
                    wi = x[13 + i]
                    ep_buf[r, EP_CUR + i] = power_scale[i] * vp[K.VP_KP] * wi ** 3.0 \
                        / vp[K.VP_ETA] / v
                fi[FI_EP_N] = r + 1
            phase = 3
        # ---- Python hooks due at this instant ----
        fi[FI_PHASE] = 0
        if py_steps > 0 and step % py_steps == 0:
            return RET_HOOKS


class CompiledFaultLayer:
    """The Python side of :func:`fault_segment` for one flight (see the module docstring).

    Built by :meth:`uascma.hifi.diagnosis.faults.FaultMonitor.compiled_layer` at the start of the
    flight;
    :meth:`steps` is what :meth:`uascma.hifi.vehicle.flight.FlightSim.steps` runs then.
    """

    def __init__(self, monitor, sim):
        self.mon = monitor
        self.sim = sim
        cfg = monitor.cfg
        af = sim.airframe
        n = af.n_rotors
        mdl = RotorFailureModel.from_airframe(af, monitor.period_s)
        # the IMM object's arrays are the ones the kernel updates in place; its initial state
        # is set by the kernel at the first filter step (initial_state of the vehicle then)
        imm = IMM(mdl, cfg.imm)
        monitor.imm = imm
        self.imm = imm
        self.meas_index = np.ascontiguousarray(MEAS_INDEX)
        self.sigmas = cfg.imm.noise.sigmas()
        self.fi = np.zeros(FI_LEN, dtype=np.int64)
        self.fi[FI_JAM_STEP] = -1
        self.fi[FI_DECL_STEP] = -1
        self.ff = np.zeros(FF_LEN)
        self.ff[FF_T_RUL] = cfg.bearing.healthy_rul_s
        self.ff[FF_MM] = 1.0
        self.br = monitor.bearing_vector()  # the motor's bearing and the prognosis's
        sp = monitor.spall
        self.spall_rotor = -1 if sp is None else int(sp.rotor)
        self.spall_onset_s = math.inf if sp is None else float(sp.onset_s)
        lv = monitor.faults.low_voltage
        self.lv_time_s = math.inf if lv is None else float(lv.time_s)
        self.imm_steps = max(round(monitor.period_s * sim.settings.gnc_rate_hz), 1)
        self.noise = np.zeros((0, 9))
        self._jam_reported = False
        self.sec_rows: list[np.ndarray] = []
        rows = 64
        self.sec_buf = np.zeros((rows, 8))
        self.imm_buf = np.zeros((rows * 20, 2 + mdl.n_modes))
        self.ep_buf = np.zeros((rows, EP_CUR + n))
        self._load_key: tuple | None = None
        self._kind = sim.plan.kind  # of the plan flown in the current segment
        self.used = False

    # ---- buffers ----
    def _size_for(self, seconds: float) -> None:
        """Buffers for ``seconds`` of flight in one segment (a flight without Python hooks)."""
        rows = int(seconds) + 8
        if self.sec_buf.shape[0] < rows:
            self.sec_buf = np.zeros((rows, self.sec_buf.shape[1]))
            self.ep_buf = np.zeros((rows, self.ep_buf.shape[1]))
        imm_rows = int(seconds * self.mon.cfg.imm.rate_hz) + 8
        if self.imm_buf.shape[0] < imm_rows:
            self.imm_buf = np.zeros((imm_rows, self.imm_buf.shape[1]))

    def _refill_noise(self, seconds: float) -> None:
        # draws of the sensor stream in blocks: the same numbers, in the same order, as one
        # standard_normal(9) per filter step (the stream serves nothing else)
        rows = max(int(seconds * self.mon.cfg.imm.rate_hz) + 8, 64)
        self.noise = self.mon.sensor_rng.standard_normal((rows, 9))
        self.fi[FI_NOISE] = 0

    def drain(self) -> None:
        """Turn the rows the kernel recorded into the monitor's and the sim's logs."""
        mon, sim, fi = self.mon, self.sim, self.fi
        dt = sim.dt_s
        js = int(fi[FI_JAM_STEP])
        sp = mon.spall
        if sp is not None:
            if fi[FI_SPALL] >= 1 and not sp.active:
                sp.active = True
            sp.spall_m = float(self.ff[FF_SPALL_M])
            if js >= 0 and not self._jam_reported:
                t_jam = round(js * dt, 9)
                sp.jam_time_s = t_jam
                sim.events.append((t_jam, f"motor {sp.rotor + 1} seized (spall at threshold)"))
                self._jam_reported = True
        ni = int(fi[FI_IMM_N])
        if ni:
            blk = self.imm_buf[:ni].copy()
            blk[:, 0] = np.round(blk[:, 0] * dt, 9)
            mon.imm_log.extend(blk.tolist())
            fi[FI_IMM_N] = 0
        ns = int(fi[FI_SEC_N])
        if ns:
            self.sec_rows.append(self.sec_buf[:ns].copy())
            fi[FI_SEC_N] = 0
        ne = int(fi[FI_EP_N])
        if ne:
            obs = mon.observer
            for row in self.ep_buf[:ne]:
                t_s = round(int(row[EP_STEP]) * dt, 9)
                mm, rm, t_rul = float(row[EP_MM]), float(row[EP_RM]), float(row[EP_T_RUL])
                t_eod, t_rem = float(row[EP_T_EOD]), float(row[EP_T_REM])
                if obs is not None:
                    obs.on_epoch(Epoch(t_s, self._kind, MH_NAMES[int(row[EP_MH])], mm, rm,
                                       t_rul, t_eod, t_rem, mon.battery_health))
                mon.second_log.append([t_s, float(row[EP_SPALL]), t_rul, mm, rm, t_eod])
                mon.motor_current_log.append([t_s, *row[EP_CUR:].tolist()])
            fi[FI_EP_N] = 0
        mon.t_rul_s = float(self.ff[FF_T_RUL])
        mon.motor_margin = float(self.ff[FF_MM])

    def _rotor_load(self) -> tuple[np.ndarray, np.ndarray]:
        sim = self.sim
        key = (id(sim.plan), int(sim.working.sum()))
        if key != self._load_key:
            self._w_full, self._f_full = self.mon.plan_rotor_load(sim)  # cached per plan
            self._load_key = key
        return self._w_full, self._f_full

    def _args(self, log, stats, steps_per_log, chunk_steps, eod_steps, py_steps, t_limit):
        """The arguments of :func:`fault_segment` for this flight now (its records)."""
        sim, mon, imm = self.sim, self.mon, self.imm
        st = sim.settings
        mdl = imm.model
        w_load, f_load = self._rotor_load()
        fa, ws = sim.loop_arrays(), imm.workspace
        loop = sim.loop_record(log, steps_per_log, stats)._replace(
            hmap_x0=float(sim.heightmap.x0_m), hmap_y0=float(sim.heightmap.y0_m),
            hmap_res=float(sim.heightmap.res_m), err_max_m=float(st.unstable_error_m),
            done_tol_m=float(st.complete_tolerance_m))
        return (
            loop,
            Schedule(chunk_steps=chunk_steps, eod_steps=eod_steps, imm_steps=self.imm_steps,
                     py_steps=py_steps, t_limit=float(t_limit)),
            Eod(load_1hz=fa.load_1hz, plan_duration_s=sim.plan.duration_s,
                eod_step_s=float(st.eod_step_s), eod_horizon_s=float(st.eod_horizon_s),
                sec_buf=self.sec_buf),
            self.fi, self.ff,
            ImmFilter(x=imm.x, p=imm.p, mu=imm.mu, pi=imm.pi, mask=mdl.mask,
                      z_last=ws.z_last, dstate=imm.dstate, ll=imm.log_likelihood,
                      confirm_steps=int(mon.cfg.imm.confirm_steps)),
            ImmModel(wind=np.asarray(sim.wind_mean_m_s, dtype=float), mass=mdl.mass_kg,
                     inv_j=mdl.inv_j, alloc=ws.alloc, drag=mdl.drag, grav=mdl.g, dt=mdl.dt,
                     f=ws.f, g=ws.g, c=ws.c, r_diag=ws.r_diag, q_diag=ws.q_diag,
                     meas_index=self.meas_index),
            Sensor(sigmas=self.sigmas, noise=self.noise, imm_buf=self.imm_buf),
            Spall(br=self.br, spall_rotor=self.spall_rotor,
                  spall_onset_s=float(self.spall_onset_s), kt=float(sim.airframe.kt),
                  friction=float(mon.cfg.spall.friction_power_at_threshold),
                  w_load=w_load, f_load=f_load),
            Epochs(lv_time_s=float(self.lv_time_s), steps_per_epoch=int(mon.steps_per_epoch),
                   ep_buf=self.ep_buf))

    def load_kernels(self) -> None:
        """Make numba load (or compile) the compiled loop for this flight's argument types now,
        with a call that returns at once (time limit already reached) and changes nothing: the
        one-off cost of a process's first flight then falls on building the flight, not on
        its wall-clock time."""
        n = self.sim.airframe.n_rotors
        log = np.zeros((4, K.LG_W + n))
        fault_segment(*self._args(log, np.zeros(6), 1, 1, 1, 0, -math.inf))

    # ---- the flight ----
    def steps(self, max_time_s: float | None) -> Generator[float, None, tuple]:
        """The loop of ``FlightSim.steps`` with the fault layer compiled; returns ``(status,
        exit_status, reason, log, stats, seconds)`` for ``FlightSim`` to build its record."""
        sim, mon = self.sim, self.mon
        self.used = True
        st = sim.settings
        n = sim.airframe.n_rotors
        steps_per_log = max(round(st.gnc_rate_hz / st.log_rate_hz), 1)
        eod_steps = max(round(st.gnc_rate_hz / st.eod_rate_hz), 1)
        py_hooks = [h for h in sim.hooks if h is not mon]
        hook_steps = [max(round(h.period_s * st.gnc_rate_hz), 1) for h in py_hooks]
        py_steps = math.gcd(*hook_steps) if hook_steps else 0
        chunk_steps = math.gcd(eod_steps, self.imm_steps, *hook_steps)
        limit = max_time_s if max_time_s is not None else (
            sim.plan.duration_s + st.time_limit_margin_s)
        cap_rows = int((limit + 10.0) * st.log_rate_hz * 3) + 16
        log = new_log(cap_rows, K.LG_W + n)
        stats = np.zeros(6)
        stats[3] = np.inf
        sim.update_eod()
        first = np.asarray([sim.second_row()], dtype=float)
        self.ff[FF_T_EOD] = sim.t_eod_s
        self.ff[FF_T_REM] = sim.t_remaining_s
        self.ff[FF_RM] = sim.reachability_margin
        self.fi[FI_STEP] = sim.gnc_step
        if not py_hooks:
            self._size_for(limit + 10.0)
        self._refill_noise(limit + 10.0 if not py_hooks else 60.0)
        exit_status = reason = None
        status = K.ST_RUNNING
        while True:
            t_limit = (max_time_s if max_time_s is not None
                       else sim.plan_t0_s + sim.plan.duration_s + st.time_limit_margin_s)
            self._kind = sim.plan.kind  # a plan changes only between segments
            code = fault_segment(*self._args(log, stats, steps_per_log, chunk_steps, eod_steps,
                                             py_steps, t_limit))
            sim.set_gnc_step(int(self.fi[FI_STEP]))
            sim.t_eod_s = float(self.ff[FF_T_EOD])
            sim.t_remaining_s = float(self.ff[FF_T_REM])
            sim.reachability_margin = float(self.ff[FF_RM])
            self.drain()
            t_s = sim.t_s
            if code == RET_STATUS:
                status = int(self.fi[FI_STATUS])
                break
            if code == RET_LIMIT:
                break
            if code == RET_BUFFER:
                if int(stats[1]) + chunk_steps // steps_per_log + 2 >= log.shape[0]:
                    log = np.vstack([log, np.zeros_like(log)])
                if self.fi[FI_NOISE] >= self.noise.shape[0]:
                    self._refill_noise(60.0 if py_hooks else max(t_limit - t_s, 0.0) + 10.0)
                continue
            if code == RET_DECLARED:
                tr = round(t_s, 9)
                mon.declare_failure(sim, tr)
                continue
            if code == RET_LV:
                mon.apply_low_voltage(sim, round(t_s, 9))
                self.fi[FI_LV_DONE] = 1
                continue
            # RET_HOOKS: the Python hooks of this instant, in their order
            step = sim.gnc_step
            for h, hs in zip(py_hooks, hook_steps, strict=True):
                if step % hs == 0:
                    h(sim, t_s)
            yield t_s
            if sim.terminated:
                exit_status, reason = "terminated", "flight termination commanded"
                break
        seconds = np.vstack([first, *self.sec_rows]) if self.sec_rows else first
        return status, exit_status, reason, log, stats, seconds
