# ESP32 boot: runs before main.py on every reset, soft ones included. Kept tiny so a mistake
# here cannot lock the board: no network, no motors, no new watchdog. It tells why the last
# reset happened (a watchdog reset shows), and if a soft reset (mpremote, Ctrl-D) left an armed
# robot's watchdog running, keeps it fed so the REPL and uploads are not cut short.
import gc

import machine

_CAUSES = {
    getattr(machine, "PWRON_RESET", -1): "power on",
    getattr(machine, "HARD_RESET", -2): "hard reset",
    getattr(machine, "WDT_RESET", -3): "WATCHDOG (the loop stalled while armed)",
    getattr(machine, "DEEPSLEEP_RESET", -4): "deep sleep",
    getattr(machine, "SOFT_RESET", -5): "soft reset",
}
print("pack: boot, reset cause:", _CAUSES.get(machine.reset_cause(), machine.reset_cause()))
del _CAUSES
try:
    import hal_esp32

    if hal_esp32.after_reset():
        print("pack: watchdog still running from before the soft reset: fed by a timer")
except Exception as e:  # never let boot.py fail: the REPL must stay reachable
    print("pack: boot:", e)
gc.collect()
