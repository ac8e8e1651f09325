"""The virtual stimulator's firmware, split by job: the normative device code.

This package is what a firmware team building the real stimulator follows,
rule for rule: every rule here is one the device enforces on its own,
whatever the host sends (docs/protocol.md, docs/safety.md). Pure logic,
bytes in and bytes out; ``sim.device_runner`` binds it to a clock and a
transport.

* ``context``: the hardware that outlives a firmware restart (non-volatile
  store, battery pack, fault settings, counters, log sink);
* ``clock``: the device's own time (never backwards, bounded steps);
* ``sessions``: a frame in, a verified command or a drop reason out;
* ``commands``: the typed command handlers, one dispatch table built once;
* ``transitions``: ``DeviceState`` x ``Phase``, one table, one
  ``transition()`` that every state change goes through;
* ``kernel``: the safety rules over plain values;
* ``outputs``: the output stage (slew, pulse trains);
* ``safe_stops``: e-stop, link loss, the fallback's hold and ramp;
* ``battery_rules``, ``slots`` (the store and its program slots),
  ``local_mode``, ``status``: the rest of the device's jobs;
* ``firmware``: the facade, ``Firmware``, that the rest of the code uses.
"""
