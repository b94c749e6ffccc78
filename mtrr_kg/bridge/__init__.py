"""Bridges: vehicles that speak another protocol join the fleet through a translator (docs/bridges.md).

A bridge speaks the manager's protocol (docs/protocol.md) on the broker side, as any vehicle does, and
the vehicle's own protocol on the other. The first is MAVLink (ArduSub, ArduRover boats, PX4):

- :mod:`mtrr_kg.bridge.config`: what one bridged vehicle is (codename, link, system id, class);
- :mod:`mtrr_kg.bridge.items`: a task → MAVLink mission items;
- :mod:`mtrr_kg.bridge.mission_upload`: the mission upload handshake, timeouts and retries;
- :mod:`mtrr_kg.bridge.commands`: COMMAND_LONG with COMMAND_ACK, timeouts and retries;
- :mod:`mtrr_kg.bridge.telemetry`: MAVLink telemetry → state vectors;
- :mod:`mtrr_kg.bridge.health`: the autopilot's own status (HEARTBEAT, STATUSTEXT) → failures, events;
- :mod:`mtrr_kg.bridge.state`: the bridge's small persistent state (restart without repeats);
- :mod:`mtrr_kg.bridge.mavlink`: the bridge core, a steppable state machine (no sockets);
- :mod:`mtrr_kg.bridge.runner`: the I/O loop around it (pymavlink link + MQTT transport).
"""
