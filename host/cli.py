"""The `pack` command: a table of subcommands, each a small handler `do_x(args)`.
Errors of any command surface as one line, `pack: <command>: <reason>`, and exit status 1."""

import argparse
import json
import os
import pathlib
import sys

from host import fleet
from sim_harness.route import ROUTES
from host.args import (DURATION_S, RATE_HZ, SEED, TILT_DEG, TRIALS, WORKERS, PackError, add_param_flag,  # noqa: F401
                       add_study_flags, controller, integer, number, out_dir, out_file, param, study_run,
                       write_error, write_json)
from host.live.server import add_live_flag
from sim_harness.failures import explain_all
from host.studies_cli import add_compare, add_courses, add_figures, do_compare, do_courses, do_figures
from host.studies_cli import add_world_flag


class Parser(argparse.ArgumentParser):
    """Usage errors are one line and exit status 1, like every other error (2 is a failed run)."""

    def error(self, message):
        self.exit(1, "%s: %s\n" % (self.prog.replace(" ", ": "), message))


class Help(argparse.ArgumentDefaultsHelpFormatter):
    """--help shows each default, unless the help text already gives it or there is none."""

    def _get_help_string(self, action):
        if "default" in (action.help or "") or action.default is None or action.default is False:
            return action.help
        return super()._get_help_string(action)


def _scenario(name):
    from sim_harness.scenario import ScenarioError, load
    try:
        return load(name)
    except ScenarioError as e:
        raise PackError(str(e)) from None


# ---- sim ---------------------------------------------------------------------------------
def do_sim(args):
    from sim_harness.figures import plots
    from sim_harness import record, runner
    from sim_harness.placement import PlacementError
    sc = _scenario(args.scenario)
    given = pathlib.Path(args.scenario)
    where = args.scenario if given.suffix or given.exists() else sc.name  # a file: its path
    if args.seed is not None:
        sc.seed = args.seed
    if args.duration_s is not None:
        sc.duration_s = args.duration_s
    if args.route is not None:
        sc.route = args.route
    out = out_dir(args.out)
    files = [out / ("%s.csv" % sc.name), out / ("%s.png" % sc.name), out / ("%s.json" % sc.name)]
    if args.json:
        files.append(out_file(args.json))
    live = _live(args, "sim", max_hz=0)  # every tick: the simulator's own time, no relay to spare
    try:
        if live is None:
            run = runner.run(sc, controller=args.controller, world=args.world)
        else:
            from host.live import feeds
            run = feeds.run_sim(sc, live, controller=args.controller, speed=args.live_speed, wait_s=args.live_wait_s,
                                world=args.world)
    except (PlacementError, ValueError) as e:
        msg = str(e)  # a start drawn from a file already names it
        raise PackError(msg if msg.startswith(str(args.scenario)) else "%s: %s" % (where, msg)) from None
    finally:
        if live is not None:
            live.close()
    summary = dict(scenario=sc.name, preset=sc.preset, controller=run.controllers[0].name,
                   params=dict(sc.gains), seed=sc.seed, duration_s=sc.duration_s, notes=run.start.notes, **run.metrics.summary())
    summary["world"] = args.world
    summary["route"] = None if run.route is None else {
        "length_m": run.route.length_m, "round": run.route.routed, "path": run.route.path}
    summary["jacobian_condition"] = record.jacobian_conditions(run)
    try:
        record.write_csv(run, files[0])
        plots.run_figure(run, files[1])
    except OSError as e:
        raise write_error(e, out) from None
    for f in files[2:]:
        write_json(f, summary)
    print(record.summary_text(run))
    j = summary["jacobian_condition"]
    print("  cond(J1) start %.1f, end %.1f, max %.1f; cond(J2) max %.2f (Eq. 1-2)"
          % (j["J1"]["start"], j["J1"]["end"], j["J1"]["max"], j["J2"]["max"]))
    print("wrote %s" % ", ".join(map(str, files)))
    return 0 if summary["success"] else 2


def add_sim(p):
    p.add_argument("--scenario", default="obstacle-course", help="built-in scenario name or a TOML file")
    p.add_argument("--controller", type=controller, help="controller name (default: the scenario's)")
    p.add_argument("--seed", type=SEED, help="override the scenario's seed")
    p.add_argument("--duration-s", type=DURATION_S, help="override the scenario's duration [s]")
    p.add_argument("--route", choices=ROUTES,
                   help="override the scenario's goal.route: planned heads along a route round the "
                   "obstacles too wide to pass under the load")
    p.add_argument("--out", default="out", help="folder for the trajectory, figure and summary")
    p.add_argument("--json", help="also write the summary here")
    p.add_argument("--world", choices=("kinematic", "mujoco"), default="kinematic",
                   help="kinematic: the exact-constraint 6-PPSS model (default); mujoco: the same "
                   "pack with mass, soft rods and force-limited drives in MuJoCo (the physics "
                   "extra; docs/PHYSICS.md)")
    add_live_flag(p)
    p.add_argument("--live-speed", type=number(0.0, 1000.0), default=1.0,
                   help="with --live: times real time (0: as fast as the simulator goes)")
    p.add_argument("--live-wait-s", type=number(0.0, 3600.0), default=0.0,
                   help="with --live: first wait up to this long for a Foxglove client to subscribe")


def _live(args, what, **options):
    """The live view of --live (host.live), or None; options go to host.live.server.LiveView."""
    if getattr(args, "live", None) is None:
        return None
    from host.live.feeds import start
    from host.live.server import LiveError
    try:
        return start(args.live, what, print_fn=lambda line: print(line, flush=True), **options)
    except LiveError as e:
        raise PackError(str(e)) from None


# ---- scenarios ---------------------------------------------------------------------------
def do_scenarios(args):
    import tomllib
    from sim_harness.scenario import SCENARIO_DIR, names
    for n in names():
        doc = tomllib.loads((SCENARIO_DIR / (n + ".toml")).read_text())
        print("%-18s %s" % (n, doc.get("description", "")))
    return 0


def add_scenarios(p):
    pass


# ---- montecarlo --------------------------------------------------------------------------
def do_montecarlo(args):
    from sim_harness.studies import montecarlo
    from sim_harness.figures import plots
    from shared_algo.params import PRESETS
    from sim_harness.placement import PlacementError
    if args.preset not in PRESETS:
        raise PackError("--preset: unknown preset %r (known: %s)" % (args.preset, ", ".join(sorted(PRESETS))))
    wrote = [out_file(args.json), out_file(args.hist or pathlib.Path(args.json).with_suffix(".png"))]
    if args.trials_json:
        wrote.append(out_file(args.trials_json))
    hist = wrote[1]
    if args.scenario is None:
        sc = montecarlo.study_scenario(preset=args.preset, tilt_deg=10.0 if args.tilt_deg is None else args.tilt_deg,
                                       horizon_s=15.0 if args.horizon_s is None else args.horizon_s,
                                       controller=args.controller, rate_hz=args.rate_hz, seed=args.seed)
    else:
        sc = _study_of_scenario(args)
    sc.gains.update(args.param)
    try:
        with study_run(args, args.json) as (engine, journal):
            rep, results = montecarlo.run_study(sc, args.trials, args.seed, workers=args.workers or None,
                                                progress=not args.quiet, engine=engine, journal=journal,
                                                world=args.world)
    except PlacementError as e:
        raise PackError(str(e)) from None
    try:
        plots.first_below_histogram({args.controller: results}, hist, tick_s=1.0 / sc.rate_hz)
    except OSError as e:
        raise write_error(e, hist) from None
    rep["histogram"] = str(hist)
    rep["params"] = dict(args.param)
    write_json(args.json, rep)
    if args.trials_json:
        write_json(args.trials_json, results)
    s, stay = rep["first_below_s"], rep["stays_below_s"]
    print("%d trials, %s, %s, %.0f deg tilt, %.0f s horizon, %s world: success %.1f%%, below 2 deg %.1f%%"
          % (rep["trials"], rep["controller"], rep["preset"], rep["tilt_deg"], rep["horizon_s"], rep["world"],
             100 * rep["success_rate"], 100 * rep["below_2deg_rate"]))
    if s["n"]:
        print("time to first below 2 deg: median %.2f s, p95 %.2f s, max %.2f s" % (s["median"], s["p95"], s["max"]))
    if stay["n"]:
        print("settled (stays below 2 deg) from: median %.2f s, p95 %.2f s, max %.2f s"
              % (stay["median"], stay["p95"], stay["max"]))
    print("failures: %s; worst residual %.1e m; node jumps %d; wall %.1f s on %d workers (%.0f steps/s)"
          % (rep["failures"] or "none", rep["max_residual_m"], rep["node_jumps"], rep["wall_s"],
             rep["workers"], rep["steps_per_s"]))
    tr = rep.get("trajectory")
    if tr is not None:
        spreads = [" / ".join("%.2f" % tr[k][q] for q in ("median", "p95", "max"))
                   for k in ("rms_orientation_error_deg", "rms_yaw_error_deg", "rms_height_error_mm")]
        times = ", ".join("never" if w["median"] is None else "%.2f s" % w["median"] for w in tr["waypoint_time_s"])
        print("tracking, RMS over the trajectory (median / p95 / max of the trials): orientation %s deg, yaw %s deg, "
              "height %s mm; median time to each waypoint: %s" % (spreads[0], spreads[1], spreads[2], times))
    for line in explain_all(rep["failures"] or ()):
        print("  why: " + line)
    print("wrote %s" % ", ".join(map(str, wrote)))
    return 0


def _study_of_scenario(args):
    """pack montecarlo --scenario: the scenario's trials from random starts (nominal placement),
    its own noise, loss, start tilt, duration and preset; the flags that would set those refused."""
    from sim_harness.scenario import ScenarioError, load
    from sim_harness.studies.compare import scenario_cell
    for flag, v in (("--tilt-deg", args.tilt_deg), ("--horizon-s", args.horizon_s)):
        if v is not None:
            raise PackError("%s: not with --scenario (the scenario's start.tilt_deg and sim.duration_s)" % flag)
    try:
        base = load(args.scenario)
    except ScenarioError as e:
        raise PackError("--scenario: %s" % e) from None
    if args.preset != "paper-sim" and args.preset != base.preset:
        raise PackError("--preset: not with --scenario (its preset is %s)" % base.preset)
    if args.rate_hz != 50.0 and args.rate_hz != base.rate_hz:
        raise PackError("--rate-hz: not with --scenario (its sim.rate_hz is %g)" % base.rate_hz)
    from sim_harness.oracle import HOST_CONTROLLERS
    if args.controller in HOST_CONTROLLERS and base.goal is not None:
        raise PackError("--controller: %r cannot run --scenario %s: it has a [goal]" % (args.controller, base.name))
    sc = scenario_cell(base, "nominal", base.noise_height_m, base.loss, args.seed)
    sc.controller = args.controller
    return sc


def add_montecarlo(p):
    p.add_argument("--trials", type=TRIALS, default=1000, help="trials")
    p.add_argument("--seed", type=SEED, default=1, help="seed of the study (trial k: montecarlo.trial_seed)")
    p.add_argument("--workers", type=WORKERS, default=0, help="processes (default 0: one per core)")
    p.add_argument("--preset", default="paper-sim", help="parameter preset")
    p.add_argument("--scenario", metavar="NAME|FILE",
                   help="the trials of this scenario instead of the balance study: random starts (nominal "
                   "placement), its noise, loss, start tilt and duration; with a [[trajectory]] the report's "
                   "'trajectory' block and a tracking line")
    p.add_argument("--tilt-deg", type=TILT_DEG, default=None, help="start tilt [deg], in [0, 45] (default 10)")
    p.add_argument("--horizon-s", type=DURATION_S, default=None,
                   help="time per trial [s], in [0.001, 3600] (default 15)")
    p.add_argument("--rate-hz", type=RATE_HZ, default=50.0, help="control rate [Hz], in [1, 1000]")
    p.add_argument("--controller", type=controller, default="toggle", help="controller name")
    add_param_flag(p)
    p.add_argument("--json", default="out/montecarlo.json", help="the report")
    p.add_argument("--hist", help="histogram PNG of the time to first get below 2 deg (default: next to --json)")
    p.add_argument("--trials-json", help="also write every trial's summary here")
    add_world_flag(p)
    add_study_flags(p)
    p.add_argument("--quiet", action="store_true", help="no progress bar")


# ---- bench -------------------------------------------------------------------------------
def do_bench(args):
    from host.fleet import bench_micropython
    from sim_harness.studies import bench
    bench.main(trials=args.trials, workers=args.workers or None, mujoco=not args.no_mujoco)
    if not args.no_micropython:
        bench_micropython.main([])
    return 0


def add_bench(p):
    p.add_argument("--trials", type=TRIALS, default=1000, help="trials of the Monte-Carlo timing")
    p.add_argument("--workers", type=WORKERS, default=0, help="processes (default 0: one per core)")
    p.add_argument("--no-micropython", action="store_true", help="skip the on-interpreter benchmark")
    p.add_argument("--no-mujoco", action="store_true", help="skip the MuJoCo world's speed (physics, closed loop)")


# ---- hil ---------------------------------------------------------------------------------
def do_hil(args):
    from host.standin import hil
    from sim_harness import runner

    def robot_values(items, flag, lo, hi):
        """["2=0.5", ...] -> {2: 0.5}; a bad item is a PackError naming the flag."""
        out = {}
        for item in items or ():
            i, eq, v = item.partition("=")
            try:
                i, v = int(i), float(v)
            except ValueError:
                i = None
            if not eq or i is None or not 0 <= i <= 5 or not lo <= v <= hi:
                raise PackError("%s: expected ROBOT=VALUE with ROBOT 0..5 and VALUE in [%g, %g], got %r"
                                % (flag, lo, hi, item))
            out[i] = v
        return out

    from shared_algo.controller import CONTROLLERS
    sc = _scenario(args.scenario)
    out_file(args.json)  # before the run
    if args.controller is not None:
        if args.controller not in CONTROLLERS:
            raise PackError("--controller: %r is not one a robot can run (known: %s)"
                            % (args.controller, ", ".join(sorted(CONTROLLERS))))
        sc.controller = args.controller
    robots = {}
    for flag, field, items, hi in (("--loss-robot", "loss", args.loss_robot, 1.0),
                                   ("--delay-robot", "delay_ms", args.delay_robot, float("inf"))):
        for i, v in robot_values(items, flag, 0.0, hi).items():
            robots.setdefault(i, {})[field] = v
    link = {"loss": args.loss, "delay_ms": args.delay_ms, "jitter_ms": args.jitter_ms,
            "uplink": args.uplink, "seed": args.link_seed, "robots": robots}
    if args.clock == "lockstep" and (args.loss or args.delay_ms or args.jitter_ms or robots or args.uplink):
        raise PackError("--loss, --delay-ms, --jitter-ms, --loss-robot, --delay-robot and --uplink "
                        "need --clock realtime (lockstep waits for every answer)")
    live = _live(args, "hil", max_hz=0)
    if live is not None:
        from host.live.feeds import hil_tick
        show = hil_tick(live, sc)
    import signal

    def ended(signum, frame):  # Ctrl-C, kill, a closed terminal: the run ends, every robot is killed
        raise KeyboardInterrupt

    # installed whatever this process inherited: started in the background by a shell without
    # job control, SIGINT comes ignored (Python then raises no KeyboardInterrupt), and a Ctrl-C
    # or `kill -INT` would have been lost while six robots ran on
    ends = [x for x in (signal.SIGINT, signal.SIGTERM, getattr(signal, "SIGHUP", None)) if x is not None]
    old_handlers = {x: signal.signal(x, ended) for x in ends}
    told = []

    def running(t, pack, ses):  # once the robots have taken their commands: the run is on
        if live is not None:
            show(t, pack, ses)
        if not told:
            told.append(t)
            print("pack: hil: %d robots running (%s, %s); Ctrl-C ends the run" % (
                len(ses.robots), args.mode, args.clock), file=sys.stderr, flush=True)

    try:
        summary, trace = hil.run_hil(sc, mode=args.mode, horizon_s=args.duration_s, clock=args.clock, world=args.world,
                                     link=link, telemetry_hz=args.telemetry_hz,
                                     reply_timeout_s=args.reply_timeout_s, mpy=args.mpy, on_tick=running)
    except hil.HilError as e:
        raise PackError(str(e).splitlines()[0]) from None
    finally:
        for x, h in old_handlers.items():
            signal.signal(x, h)
        if live is not None:
            live.close()
    if args.compare:  # the pure simulation in the same world
        ref = runner.run(sc, horizon_s=args.duration_s, world="mujoco" if args.world == "mujoco" else "kinematic")
        summary["max_deviation_from_sim_m"] = hil.max_deviation_m(trace, ref.trace)
    write_json(args.json, summary)
    world = {"motive": "; world: fake Motive, NatNet 4.1 -> the relay",
             "mujoco": "; world: MuJoCo's physics"}.get(summary.get("world"), "")
    print("%s host-in-the-loop (%s, %s, 6 robots on %s%s): %s" % (
        sc.name, summary["mode"], summary["clock"],
        summary["interpreter"].split(",")[0].split("=")[-1].strip("'"), world,
        "SUCCESS" if summary["success"] else "FAILED: " + ", ".join(summary["failures"])))
    print("  below 2 deg after %s; final tilt %.2f deg; goal error %.3f m" % (
        "never" if summary["first_below_s"] is None else "%.2f s" % summary["first_below_s"],
        summary["final_tilt_deg"], summary["goal_error_m"]))
    for line in explain_all(summary["failures"]):
        print("  why: " + line)
    if summary.get("trajectory_rms_orientation_error_deg") is not None:  # a [[trajectory]], followed on the robots
        print("  trajectory (%s): orientation error RMS %.2f, max %.2f deg; yaw error RMS %.2f deg; height error "
              "RMS %.1f, max %.1f mm" % (
                  "each robot follows it on board" if summary["mode"] == "onboard" else "the host's controllers",
                  summary["trajectory_rms_orientation_error_deg"], summary["trajectory_max_orientation_error_deg"],
                  summary["trajectory_rms_yaw_error_deg"], 1000 * summary["trajectory_rms_height_error_m"],
                  1000 * summary["trajectory_max_height_error_m"]))
    if summary["clock"] == "realtime":
        print("  real time: %.2f s wall for %.2f s simulated at %g Hz; %d late ticks, worst lag %.1f ms; "
              "telemetry %g Hz" % (summary["wall_s"], summary["horizon_s"], summary["rate_hz"],
                                   summary["late_ticks"], summary["max_tick_lag_ms"], summary["telemetry_hz"]))
    for r in summary["per_robot"]:
        extra = ""
        if summary["clock"] == "realtime":
            ln = summary["link"]["robots"][r["robot"]]
            extra = " (link: loss %g, delay %g ms, jitter %g ms%s)" % (
                ln["loss"], ln["delay_ms"], ln["jitter_ms"],
                "; telemetry dropped %d" % r["telemetry_dropped"] if "telemetry_dropped" in r else "")
        print("  robot %d: sent %d, answered %d, dropped %d, received %s, rejected %s, missed %s, "
              "free heap after gc at worst %s B%s" % (
                  r["robot"], r["sent"], r["answered"], r["dropped"], r["received"], r["rejected"],
                  r["missed"], r["worst_free_heap"], extra))
    if "max_deviation_from_sim_m" in summary:
        print("  largest deviation from the pure simulation: %.2e m" % summary["max_deviation_from_sim_m"])
    print("wrote %s" % args.json)
    return 0 if summary["success"] else 2


def add_hil(p):
    p.epilog = ("--clock lockstep (default) is deterministic: the simulator waits for every robot's "
                "answer each tick. --clock realtime ticks against the wall clock; the robots run "
                "their real-time loop (250 ms timeout) and the simulator uses each robot's newest "
                "telemetry. Only there can a per-robot link model (seeded) drop packets with "
                "probability --loss and hold the rest --delay-ms plus uniform(0, --jitter-ms): "
                "sim -> robot, and robot -> sim too with --uplink. Example: pack hil --clock realtime "
                "--loss 0.2 --delay-ms 5 --jitter-ms 3 --loss-robot 2=0.5")
    p.add_argument("--scenario", default="balance", help="built-in scenario name or a TOML file")
    p.add_argument("--mode", choices=("onboard", "offboard"), default="onboard",
                   help="onboard: robots run the controller; offboard: the host does (the paper's lab)")
    p.add_argument("--controller", help="controller name (default: the scenario's)")
    p.add_argument("--mpy", action="store_true",
                   help="robots run the firmware compiled by mpy-cross, as `pack deploy --mpy` "
                        "leaves a board")
    p.add_argument("--clock", choices=("lockstep", "realtime"), default="lockstep",
                   help="lockstep (deterministic, default) or realtime (wall clock, link model)")
    p.add_argument("--duration-s", type=DURATION_S, help="override the scenario's duration [s]")
    p.add_argument("--loss", type=number(0.0, 1.0), default=0.0,
                   help="realtime: probability a packet is dropped (default 0)")
    p.add_argument("--delay-ms", type=number(0.0, 10000.0), default=0.0, help="realtime: link delay [ms] (default 0)")
    p.add_argument("--jitter-ms", type=number(0.0, 10000.0), default=0.0,
                   help="realtime: extra delay, uniform in [0, J] ms")
    p.add_argument("--loss-robot", action="append", metavar="ROBOT=P",
                   help="realtime: loss of one robot's link (repeatable), e.g. 2=0.5")
    p.add_argument("--delay-robot", action="append", metavar="ROBOT=MS",
                   help="realtime: delay of one robot's link [ms] (repeatable)")
    p.add_argument("--uplink", action="store_true",
                   help="realtime: the link model applies to robot -> sim telemetry too")
    p.add_argument("--link-seed", type=int, default=1, help="seed of the link model (default 1)")
    p.add_argument("--telemetry-hz", type=number(0.1, 100.0), default=100.0,
                   help="realtime: the robots' telemetry rate, [0.1, 100] (default 100)")
    p.add_argument("--reply-timeout-s", type=number(0.01, 600.0), default=2.0,
                   help="a robot silent this long is an error and every robot is killed (default 2)")
    p.add_argument("--world", choices=("direct", "motive", "mujoco"), default="direct",
                   help="direct: sim state -> sensing in process; motive: sim -> fake Motive (NatNet 4.1) -> "
                        "the relay -> robots, as in the lab (lockstep only); mujoco: direct, the pack moved "
                        "by MuJoCo's physics, the robots' wheel speeds its drives' set-points (the physics "
                        "extra; docs/PHYSICS.md)")
    p.add_argument("--compare", action="store_true", help="also run the pure simulation and report the deviation")
    add_live_flag(p)
    p.add_argument("--json", default="out/hil.json", help="the run's summary (default: out/hil.json)")


# ---- relay -------------------------------------------------------------------------------
def do_relay(args):
    import socket
    from host.relay import mocap, packconfig, relay
    try:
        cfg = packconfig.load(args.config)
        packconfig.check_provisioned(cfg)  # an old relay config against the provisioned pack file
        if args.offboard:
            cfg.mode = "offboard"
        key = cfg.key()
        if cfg.source == "sim":  # the simulator as a mocap source: imported (and registered) only
            from host.standin import sim_source  # noqa: F401  when a relay config asks for it
        source = mocap.make_source(cfg.source, **cfg.source_options)
    except (packconfig.PackConfigError, mocap.MocapError) as e:
        raise PackError(str(e)) from None
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind((args.bind, 0))
    sock.setblocking(False)
    rec = None
    if args.record:
        from host.relay.recording import Recorder, RecordingError
        try:
            rec = Recorder(args.record, config=cfg)
        except RecordingError as e:
            sock.close()
            raise PackError(str(e)) from None
    try:
        live = _live(args, "relay")
    except PackError:
        sock.close()
        raise
    if live is not None:  # the live view stands where the recorder does, and passes it on
        from host.live.feeds import RelayFeed
        rec = RelayFeed(live, rec)
    try:
        r = relay.Relay(cfg, key, sock=sock, recorder=rec)
    except relay.AddressError as e:  # it names the file and the robot
        sock.close()
        raise PackError(str(e)) from None
    except OSError as e:
        sock.close()
        raise PackError("cannot resolve a robot address: %s" % e) from None
    silent = []
    if cfg.digests:  # each robot's deployed config against the pack file, before anything moves
        bad, silent = r.check_robots()
        if bad:
            sock.close()
            raise PackError("; ".join(bad))
    if rec is not None:
        rec.attach(r)
    try:
        source.open()
    except mocap.MocapError as e:
        sock.close()
        raise PackError(str(e)) from None
    port = sock.getsockname()[1]
    advert = None
    if not args.no_advertise:  # so other host tools can find the relay (DNS-SD)
        from host.fleet import mdns
        try:
            advert = mdns.register_relay(port, interfaces=None if args.bind == "0.0.0.0" else [args.bind])
        except Exception as e:  # noqa: BLE001  (no network for mDNS: the relay still runs)
            print("relay: not advertised over mDNS: %s" % e)
    from host.fleet.home import key_id
    print("relay: %s (%s): %s mode, %s controller, %d robots, mocap %s, telemetry on UDP %d, key id %s"
          % (cfg.path, getattr(cfg, "kind", "relay config"), cfg.mode, cfg.controller, len(r.links),
             cfg.source, port, key_id(key)))
    if silent:
        print("relay: robot%s %s did not answer yet: %s deployed config is checked when %s telemetry comes"
              % ("" if len(silent) == 1 else "s", " ".join(map(str, silent)),
                 *(("its", "its") if len(silent) == 1 else ("their", "their"))))
    import signal
    asked = []  # the signal that asked the relay to end

    def end(signum, frame):  # Ctrl-C, kill, a closed terminal: end between frames, robots stopped
        if asked:
            raise KeyboardInterrupt  # a second time: at once
        asked.append(signal.Signals(signum).name)

    ends = [x for x in (signal.SIGINT, signal.SIGTERM, getattr(signal, "SIGHUP", None)) if x is not None]
    old_handlers = {x: signal.signal(x, end) for x in ends}
    from host.fleet import oplog
    from host.relay.status import Reporter
    report = Reporter(verbose=args.verbose, long_line=relay.status_line)
    try:
        relay.run(r, source, duration_s=args.duration_s, stop=lambda: asked, report=report,
                  operator=oplog.Tail())
    finally:
        for x, h in old_handlers.items():
            signal.signal(x, h)
        source.close()
        sock.close()
        if advert is not None:
            advert.close()
        if rec is not None:
            from host.relay.recording import RecordingError
            try:
                rec.close()
                if args.record:
                    print("relay: recorded to %s" % args.record)
            except RecordingError as e:
                print("pack: relay: recording: %s" % e, file=sys.stderr)
        if live is not None:
            live.close()
    for line in report.lines(r.status()) + report.summary(args.record):
        print(line)
    if asked:
        print("pack: relay: ended by %s; every robot was sent a stop" % asked[0], file=sys.stderr)
        return 130
    return 0


def _rehearsal():
    from host.standin import rehearsal
    return rehearsal


def add_relay(p):
    p.add_argument("--config", required=True,
                   help="the pack file (its [[robot]], [relay] and [mocap] tables), or an old relay config")
    p.add_argument("--offboard", action="store_true", help="run the six controllers here, send velocities")
    p.add_argument("--duration-s", type=float, help="stop after this long (default: until Ctrl-C)")
    p.add_argument("--verbose", action="store_true",
                   help="the long status line each second: every robot's rates and every warning, "
                   "instead of a short line and each warning once when it starts and once when it clears")
    p.add_argument("--bind", default="0.0.0.0", help="local address for the robots' telemetry")
    p.add_argument("--no-advertise", action="store_true", help="do not advertise the relay over mDNS (DNS-SD)")
    p.add_argument("--record", metavar="FILE.mcap",
                   help="record the session (frames, packets, telemetry, status) for Foxglove and pack replay")
    add_live_flag(p)


# ---- replay ------------------------------------------------------------------------------
def do_replay(args):
    from host.relay import replay
    return replay.do_replay(args)


def add_replay(p):
    from host.relay import replay
    replay.add_replay(p)


# ---- plot --------------------------------------------------------------------------------
def do_plot(args):
    from host.relay import plot
    return plot.do_plot(args)


def add_plot(p):
    from host.relay import plot
    plot.add_plot(p)


# ---- fake-motive --------------------------------------------------------------------------
def do_fake_motive(args):
    from host import natnet
    from host.standin import fake_motive, motive_pack, motive_world
    from sim_harness import runner
    pack = motive_pack.pack_argument(args)
    if pack is not None:  # the world, the bodies' names and where to serve: the pack file's
        sc, names, serve = motive_pack.from_pack_file(pack, args)
    else:
        sc, names = _scenario(args.scenario or "obstacle-course"), None
        serve = motive_pack.fill({k: getattr(args, k) for k in motive_pack.DEFAULTS})
    try:
        version = natnet.natnet_version(args.natnet)
    except natnet.NatNetError as e:
        raise PackError("--natnet: %s" % e) from None
    run = runner.run(sc)
    try:
        fake = fake_motive.FakeMotive(motive_world.trace_bodies_fn(run, names), version=version,
                                      rate_hz=serve["rate_hz"], command_port=serve["command_port"],
                                      data_port=serve["data_port"], multicast=serve["multicast"],
                                      interface=serve["interface"], multicast_group=serve["multicast_group"])
    except OSError as e:
        raise PackError("cannot open sockets on %s (command %d, data %d): %s"
                        % (serve["interface"], serve["command_port"], serve["data_port"], e)) from None
    where = "multicast %s:%d" % (fake.multicast_group, fake.data_port) if serve["multicast"] else "unicast"
    print("fake-motive: %s%s (%d ticks simulated), NatNet %d.%d, %g Hz, command %s:%d, frames by %s, for %g s"
          % (sc.name, " (preset %s, from %s)" % (sc.preset, pack) if pack else "", len(run.trace.t), version[0],
             version[1], serve["rate_hz"], serve["interface"], fake.command_port, where, args.duration_s), flush=True)
    if names is None:
        obstacles = ", obstacle0..obstacle%d (discs)" % (len(sc.discs) - 1) if sc.discs else ""
        print("  bodies: robot0..robot5, corner0..corner2 (load nodes)%s%s"
              % (obstacles, "; polygons are not streamed" if sc.polygons else ""), flush=True)
    else:
        print("  bodies, as the pack file's relay names them: %s (robots), %s (load corners)%s" % (
            " ".join(names["robots"]), " ".join(names["corners"]),
            ", %s (obstacles)" % " ".join(names["obstacles"]) if names["obstacles"] else ""), flush=True)
    fake_motive.serve_and_report(fake, args.duration_s)
    return 0


def add_fake_motive(p):
    from host.standin.fake_motive import add_server_arguments
    p.add_argument("packfile", nargs="?", metavar="PACKFILE",
                   help="the pack file: its [rehearsal] world and frame rate, its relay's body names, "
                   "its [mocap] address and ports (flags win); without it, --scenario's world on Motive's defaults")
    p.add_argument("--pack", metavar="FILE", help="the pack file, as PACKFILE")
    p.add_argument("--scenario", help="the simulated world to serve (default: the pack file's [rehearsal] "
                   "scenario or its preset's own; without a pack file obstacle-course)")
    add_server_arguments(p)
    p.set_defaults(rate_hz=None, command_port=None, data_port=None, interface=None, multicast=None,
                   multicast_group=None)  # not given: the pack file's, else Motive's own


COMMANDS = {
    "sim": (do_sim, add_sim, "simulate one scenario: trajectory CSV, figure and summary"),
    "scenarios": (do_scenarios, add_scenarios, "list the built-in scenarios"),
    "montecarlo": (do_montecarlo, add_montecarlo, "the 1,000-trial re-balancing study of Sec. VI.A"),
    "hil": (do_hil, add_hil, "host-in-the-loop: six real firmware instances on MicroPython, lockstep"),
    "replay": (do_replay, add_replay, "feed a recorded session (MCAP) back through the relay or the simulator"),
    "plot": (do_plot, add_plot, "one figure (PNG) and CSV of a recorded session: tilt, paths, robot states, events"),
    "fake-motive": (do_fake_motive, add_fake_motive, "serve a simulated scenario over NatNet, as Motive does"),
    "relay": (do_relay, add_relay, "the mocap relay: each robot gets only its own measurement"),
    "rehearse": (lambda args: _rehearsal().do_rehearse(args), lambda p: _rehearsal().add_rehearse(p),
                 "the lab day on one machine, closed loop: six stand-in boards, fake Motive, the relay"),
    "provision": fleet.COMMANDS["provision"],
    "flash": fleet.COMMANDS["flash"],
    "deploy": fleet.COMMANDS["deploy"],
    "discover": fleet.COMMANDS["discover"],
    "arm": fleet.COMMANDS["arm"],
    "start": fleet.COMMANDS["start"],
    "stop": fleet.COMMANDS["stop"],
    "estop": fleet.COMMANDS["estop"],
    "clear-estop": fleet.COMMANDS["clear-estop"],
    "monitor": fleet.COMMANDS["monitor"],
    "compare": (do_compare, add_compare, "identical seeded trials for several controllers: one table"),
    "courses": (do_courses, add_courses,
                "the generated obstacle-course benchmark: success per controller and course family"),
    "figures": (do_figures, add_figures, "regenerate the paper's figures and their numbers (docs/RESULTS.md)"),
    "bench": (do_bench, add_bench, "speed of the simulator and of the controller on MicroPython"),
}


def parser():
    ap = Parser(prog="pack", description="Robotic pack toolkit: simulate, study, "
                "flash and run six communication-free load-carrying robots.")
    sub = ap.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)
    for name, (_, add, help_text) in COMMANDS.items():
        add(sub.add_parser(name, help=help_text, description=help_text, formatter_class=Help))
    return ap


def main(argv=None):
    """Run one command; returns the exit status."""
    ap = parser()
    try:
        args = ap.parse_args(argv)
    except SystemExit as e:  # --help (0) or a usage error (1)
        return e.code
    if not args.command:
        ap.print_help()
        return 1
    handler = COMMANDS[args.command][0]
    try:
        rc = handler(args)
        sys.stdout.flush()  # a closed pipe shows here, not at exit
        return rc
    except PackError as e:
        print("pack: %s: %s" % (args.command, e), file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("pack: %s: interrupted" % args.command, file=sys.stderr)
        return 130
    except BrokenPipeError:  # `pack sim | head`: stop quietly (the recipe of Python's signal docs)
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141


if __name__ == "__main__":
    import host.cli  # not this __main__ copy: its COMMANDS table is the one the modules know
    sys.exit(host.cli.main())
