"""What one bridged MAVLink vehicle is: its codename, its link, its system id, its class, its policy.

A :class:`BridgeConfig` comes from the command line (``mtrr bridge mavlink --codename …``), optionally
completed from the fleet description (:func:`describe_from_fleet`: the vehicle's class, its
capabilities and its ``mtrr:mavlinkSystemId``), or from a TOML file for several vehicles
(:func:`load_config`). Every refusal is a :class:`~mtrr_kg.errors.ConfigError` naming the file, the
vehicle and the field.
"""

from __future__ import annotations

import dataclasses
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from mtrr_kg.errors import ConfigError, InputError

AbortAction = Literal["rtl", "hold"]
DepthSource = Literal["altitude", "pressure"]
ABORT_ACTIONS: tuple[str, ...] = ("rtl", "hold")
DEPTH_SOURCES: tuple[str, ...] = ("altitude", "pressure")


@dataclass(frozen=True)
class BridgeConfig:
    """One MAVLink vehicle behind a bridge.

    - ``system_id``: the vehicle's MAVLink system id; None takes the first system whose HEARTBEAT
      arrives (and then only that one).
    - ``kind``: ``"AUV"`` (depth is a negative relative altitude) or ``"USV"``; None takes it from the
      HEARTBEAT's MAV_TYPE (MAV_TYPE_SUBMARINE → AUV, anything else → USV).
    - ``onboard_planning``: the vehicle is described with ``mtrr:OnboardPlanning``: it receives
      high-level tasks, and a SURVEY is accepted (expanded into a lawn-mower of waypoints).
    - ``abort_action``: what ABORT makes the vehicle do: ``rtl`` (MAV_CMD_NAV_RETURN_TO_LAUNCH) or
      ``hold`` (MAV_CMD_DO_PAUSE_CONTINUE, hold position).
    - ``state_rate_hz``: state vectors per second at most (0: only on REPORT_STATE).
    - ``heartbeat_timeout``: seconds without a HEARTBEAT after which the link is lost (silence).
    - ``upload_timeout``/``upload_retries``: the mission protocol's per-message timeout (1.5 s) and
      retries (5), as mavlink.io recommends; ``command_timeout``/``command_retries`` for COMMAND_LONG.
    - ``state_file``: where the bridge keeps its small state (tasks seen, task in progress), so that a
      restart re-sends nothing twice and loses nothing; None keeps it in memory only.
    """

    codename: str
    connect: str
    system_id: int | None = None
    kind: str | None = None
    onboard_planning: bool = False
    abort_action: AbortAction = "rtl"
    state_rate_hz: float = 1.0
    heartbeat_timeout: float = 3.0
    upload_timeout: float = 1.5
    upload_retries: int = 5
    command_timeout: float = 1.0
    command_retries: int = 3
    hover_seconds: float = 30.0
    survey_spacing: float = 50.0
    depth_source: DepthSource = "altitude"
    fluid_density: float = 1025.0  # kg/m³, sea water (ArduSub's default is fresh water, 1000)
    surface_pressure_hpa: float = 1013.25
    source_system: int = 255  # the bridge's own MAVLink system id (a ground station's)
    source_component: int = 190  # MAV_COMP_ID_MISSIONPLANNER
    state_file: Path | None = None
    capabilities: frozenset[str] = field(default_factory=frozenset)

    def __post_init__(self) -> None:
        where = f"bridge for {self.codename!r}"
        if not self.codename or any(c in self.codename for c in "/+#"):
            raise ConfigError(f"bridge codename {self.codename!r}: must be one MQTT topic level")
        if not self.connect:
            raise ConfigError(f"{where}: connect: a pymavlink URL is needed, e.g. udpin:127.0.0.1:14550")
        if self.system_id is not None and not 1 <= self.system_id <= 255:
            raise ConfigError(f"{where}: system_id {self.system_id}: a MAVLink system id is 1..255")
        if self.kind is not None and self.kind not in ("AUV", "USV"):
            raise ConfigError(f"{where}: kind {self.kind!r}: expected AUV or USV")
        if self.abort_action not in ABORT_ACTIONS:
            raise ConfigError(f"{where}: abort_action {self.abort_action!r}: expected rtl or hold")
        if self.depth_source not in DEPTH_SOURCES:
            raise ConfigError(f"{where}: depth_source {self.depth_source!r}: expected altitude or pressure")
        self._check_numbers(where)

    def _check_numbers(self, where: str) -> None:
        """Rates, times and counts in range (ConfigError naming the field otherwise)."""
        for name in ("state_rate_hz", "hover_seconds"):
            if getattr(self, name) < 0:
                raise ConfigError(f"{where}: {name} {getattr(self, name)}: must be >= 0")
        for name in ("heartbeat_timeout", "upload_timeout", "command_timeout", "survey_spacing"):
            if getattr(self, name) <= 0:
                raise ConfigError(f"{where}: {name} {getattr(self, name)}: must be > 0")
        for name in ("upload_retries", "command_retries"):
            if getattr(self, name) < 0:
                raise ConfigError(f"{where}: {name} {getattr(self, name)}: must be >= 0")
        if self.fluid_density <= 0 or self.surface_pressure_hpa <= 0:
            raise ConfigError(f"{where}: fluid_density and surface_pressure_hpa must be > 0")


def _fields() -> dict[str, dataclasses.Field[Any]]:
    return {f.name: f for f in dataclasses.fields(BridgeConfig)}


def describe_from_fleet(config: BridgeConfig, fleet_file: Path) -> BridgeConfig:
    """``config`` completed from the fleet description: class, capabilities, MAVLink system id.

    Values already set in ``config`` (an explicit ``--system-id`` or ``--kind``) win. ConfigError
    when the file has no vehicle with that codename, or when the description contradicts ``config``.
    """
    from mtrr_kg import vocab
    from mtrr_kg.plan import parse_fleet, read_rdf

    try:
        graph = read_rdf(fleet_file)
        vehicles = parse_fleet(graph)
    except InputError as exc:
        raise ConfigError(f"{fleet_file}: {exc}") from None
    found = [v for v in vehicles.values() if v.codename == config.codename]
    if not found:
        raise ConfigError(f"{fleet_file}: no vehicle with codename {config.codename!r}")
    vehicle = found[0]
    from rdflib import URIRef

    ids = list(graph.objects(URIRef(vehicle.iri), vocab.mavlinkSystemId))
    system_id = config.system_id
    if ids:
        try:
            described = int(str(ids[0]))
        except ValueError:
            raise ConfigError(
                f"{fleet_file}: vehicle {config.codename}: mtrr:mavlinkSystemId {str(ids[0])!r} "
                "is not an integer"
            ) from None
        if system_id is not None and system_id != described:
            raise ConfigError(
                f"{fleet_file}: vehicle {config.codename} has mtrr:mavlinkSystemId {described}, "
                f"but the bridge was told {system_id}"
            )
        system_id = described
    kind = config.kind or (vehicle.kind if vehicle.kind in ("AUV", "USV") else None)
    return dataclasses.replace(
        config,
        system_id=system_id,
        kind=kind,
        onboard_planning=config.onboard_planning or str(vocab.OnboardPlanning) in vehicle.capabilities,
        capabilities=vehicle.capabilities,
    )


def load_config(path: Path) -> tuple[dict[str, Any], list[BridgeConfig]]:
    """A TOML bridge file: ``(top-level settings, one BridgeConfig per [[vehicle]] table)``.

    Top-level keys: ``broker`` (URL), ``fleet`` (a fleet description, relative to the file) and
    ``state_dir`` (where each vehicle's state file goes, ``{codename}.json``, relative to the file).
    Each ``[[vehicle]]`` table takes the fields of :class:`BridgeConfig`. ConfigError names the file,
    the vehicle and the key for anything unknown or of the wrong type.
    """
    data = _read_toml(path)
    top = _top_level(path, data)
    tables = data.get("vehicle")
    if not isinstance(tables, list) or not tables:
        raise ConfigError(f"{path}: no [[vehicle]] table")
    base = path.parent
    fleet = base / top["fleet"] if "fleet" in top else None
    state_dir = base / top["state_dir"] if "state_dir" in top else None
    configs: list[BridgeConfig] = []
    for i, table in enumerate(tables, 1):
        config = _vehicle_config(path, i, table, state_dir)
        configs.append(describe_from_fleet(config, fleet) if fleet is not None else config)
    names = [c.codename for c in configs]
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        raise ConfigError(f"{path}: codename(s) {', '.join(dupes)} appear more than once")
    return top, configs


def _read_toml(path: Path) -> dict[str, Any]:
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read: {exc.strerror}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None


def _top_level(path: Path, data: dict[str, Any]) -> dict[str, str]:
    """The top-level keys (broker, fleet, state_dir): known, and strings."""
    top = {k: v for k, v in data.items() if k != "vehicle"}
    unknown = set(top) - {"broker", "fleet", "state_dir"}
    if unknown:
        raise ConfigError(f"{path}: unknown top-level key(s) {', '.join(sorted(unknown))}")
    for key in top:
        if not isinstance(top[key], str):
            raise ConfigError(f"{path}: {key}: expected a string")
    return top


def _vehicle_config(path: Path, i: int, table: object, state_dir: Path | None) -> BridgeConfig:
    """The ``i``-th ``[[vehicle]]`` table as a config: known keys of the right type, the state file
    relative to the configuration file (or ``state_dir``/codename.json)."""
    name = table.get("codename", f"#{i}") if isinstance(table, dict) else f"#{i}"
    where = f"{path}: vehicle {name}"
    if not isinstance(table, dict):
        raise ConfigError(f"{where}: expected a table")
    fields = _fields()
    kwargs: dict[str, Any] = {}
    for key, value in table.items():
        if key not in fields or key == "capabilities":
            raise ConfigError(f"{where}: unknown key {key!r}")
        kwargs[key] = _typed(where, key, value, fields[key])
    if "state_file" in kwargs:
        kwargs["state_file"] = path.parent / kwargs["state_file"]
    elif state_dir is not None and "codename" in kwargs:
        kwargs["state_file"] = state_dir / f"{kwargs['codename']}.json"
    for required in ("codename", "connect"):
        if required not in kwargs:
            raise ConfigError(f"{where}: {required}: missing")
    try:
        return BridgeConfig(**kwargs)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None


def _typed(where: str, key: str, value: Any, spec: dataclasses.Field[Any]) -> Any:
    """``value`` checked against the field's declared type (TOML gives str/int/float/bool)."""
    kind = str(spec.type)
    if "bool" in kind:
        ok = isinstance(value, bool)
    elif "float" in kind:
        ok = isinstance(value, int | float) and not isinstance(value, bool)
        value = float(value) if ok else value
    elif "int" in kind:
        ok = isinstance(value, int) and not isinstance(value, bool)
    else:  # str, Path, Literal[...] of str
        ok = isinstance(value, str)
    if not ok:
        raise ConfigError(f"{where}: {key}: {value!r} is not of type {kind}")
    return value
