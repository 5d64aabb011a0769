# Runs ON the board (MicroPython), sent by `pack deploy` through the raw REPL after the upload:
# imports what main.py imports, checks config.json and the key with the firmware's own check,
# makes the robot's controller as the app will (its module, its params), turns the motors off,
# and prints one line "SELFTEST {...}" that the host reads. It starts no network and no app.
# Also runs on the unix port (host-in-the-loop, the deploy tests).


def _selftest():
    import gc
    import sys
    r = {"platform": sys.platform, "errors": [], "exception": None,
         "micropython": "%d.%d.%d" % sys.implementation.version[:3],
         "mpy": getattr(sys.implementation, "_mpy", 0)}
    gc.collect()
    r["free_start"] = gc.mem_free()
    try:
        if sys.platform == "esp32":
            import hal_esp32
            hal = hal_esp32.Hal()
        else:
            import hal_unix
            hal = hal_unix.Hal(("main.py", "config.json"))
        hal.stop()
        import fwconfig
        cfg, errors = fwconfig.load(hal.config_path(), hal)
        r["errors"] = errors
        for k in ("id", "port", "mode", "controller", "preset", "wifi_ssid", "params"):
            r[k] = cfg.get(k)
        pins = cfg.get("motor_pins") or []
        key = cfg.get("key")
        if key:
            import binascii
            import hashlib
            r["key_id"] = binascii.hexlify(
                hashlib.sha256(b"robotic-pack key id" + key).digest()).decode()[:8]
        robot = None if errors else (cfg["controller"], cfg["id"], cfg["preset"], cfg["params"])
        del cfg, key
        del sys.modules["fwconfig"]  # as main.py does, before the app makes its controller
        del fwconfig
        gc.collect()
        if sys.platform == "esp32" and pins:
            import machine
            for p in pins:  # both bridge inputs low: the wheels coast
                machine.Pin(p[0], machine.Pin.OUT, value=0)
                machine.Pin(p[1], machine.Pin.OUT, value=0)
            r["motors"] = "off (GPIO %s driven low)" % " ".join(
                "%d %d" % (p[0], p[1]) for p in pins)
        else:
            r["motors"] = "off (virtual motors)" if sys.platform != "esp32" else "off (no pins)"
        import app
        r["fw"] = "%d.%d.%d" % app.FW
        from shared_algo import wire
        r["wire"] = wire.VERSION
        if robot is not None:  # the controller the app will make, with the config's params
            from shared_algo.controller import make_controller, params_for
            try:
                p = params_for(robot[0], robot[2], robot[3])
            except ValueError as e:  # a name it does not take, a value out of range: as app.py
                r["errors"].append("%s: params: %s: %s" % (hal.config_path(), robot[0], e))
                p = None
            if p is not None:
                make_controller(robot[0], robot[1], p)
                r["controller_made"] = robot[0]
        import os
        r["nomain"] = "nomain" in os.listdir()
    except Exception as e:  # MemoryError, ImportError, SyntaxError: told to the host
        r["exception"] = "%s: %s" % (type(e).__name__, e)
        try:  # where a module does not compile or import: the traceback's last 'File "...", line N'
            if not isinstance(e, MemoryError):
                import io
                buf = io.StringIO()
                sys.print_exception(e, buf)
                at = [ln.strip() for ln in buf.getvalue().splitlines() if ln.strip().startswith("File ")]
                if at:
                    r["exception"] += " (%s)" % at[-1].split(", in ")[0]
        except Exception:  # noqa: BLE001  (out of heap for the traceback: the message stands)
            pass
    gc.collect()
    r["free"] = gc.mem_free()
    return r


print("SELFTEST", repr(_selftest()))
del _selftest
