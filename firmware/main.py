# Robot entry point: the same file on the ESP32 (run after boot.py) and on the unix port
#   micropython -X heapsize=100K firmware/main.py [config.json]
# Picks the HAL by sys.platform, loads config.json, runs the app. Ctrl-C (KeyboardInterrupt,
# SIGINT on the host) stops the motors and returns to the REPL, so mpremote can always get in.
# Safe mode (ESP32): a file `nomain` on the board, or the BOOT button (GPIO0) held as main.py
# starts, skips the app (see hal_esp32.safe_mode).

import gc
import sys

if sys.platform == "esp32":
    import hal_esp32 as _hal_mod
else:
    import hal_unix as _hal_mod
    _root = sys.path[0].rsplit("/", 1)[0] if "/" in sys.path[0] else ".."
    if _root not in sys.path:
        sys.path.append(_root)  # the repo root, where shared_algo lives


def explain(e):
    """e in one line: "file line N: Type: message" (the last frame its traceback names)."""
    import io
    s = io.StringIO()
    sys.print_exception(e, s)
    t = s.getvalue().strip().split("\n")
    f = [x.split('"') for x in t if 'File "' in x]
    return (f[-1][1].split("/")[-1] + f[-1][2].split(",")[1] + ": " if f else "") + t[-1].strip()


def main(argv=None):
    if sys.platform == "esp32":
        hal = _hal_mod.Hal()
    else:
        hal = _hal_mod.Hal(sys.argv if argv is None else argv)
    why = hal.safe_mode()
    if why:
        print("pack: safe mode (%s): app not started" % why)
        return
    try:
        import fwconfig
        cfg, errors = fwconfig.load(hal.config_path(), hal)
        cfg["digest"] = fwconfig.digest(cfg)  # of the deployed config: telemetry's digest
        del sys.modules["fwconfig"]  # needed once: give its code's heap back to the loop
        del fwconfig
        gc.collect()
        errors += hal.setup(cfg)
        import app
        try:
            robot = app.Robot(hal, cfg, errors)
        except Exception as e:  # making its controller (module: SyntaxError, ImportError; heap)
            gc.collect()
            errors.append("%s: controller: %s: %s" % (hal.config_path(), cfg["controller"], explain(e)))
            robot = app.Robot(hal, cfg, errors)  # the fault state: no controller
        robot.run()
    except KeyboardInterrupt:
        hal.stop()
        print("pack: KeyboardInterrupt: motors stopped")
        hal.release()
    except Exception:
        hal.stop()
        print("pack: crashed, motors stopped")
        raise
    finally:
        hal.stop()


main()
