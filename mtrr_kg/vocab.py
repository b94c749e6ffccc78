"""Every IRI the code uses, defined once.

The ontology (``ontology/mtrr.ttl``) declares each ``MTRR`` term listed here; a conformance test
checks that. Data IRIs (missions' named graphs, reports) are minted here too, deterministically from
mission ids and message ids, so that a replayed report lands on the same node and is never written twice.
"""

from __future__ import annotations

from urllib.parse import quote

from rdflib import Namespace, URIRef
from rdflib.namespace import OWL, PROV, RDF, RDFS, XSD

__all__ = [
    "DATA",
    "FLEET_GRAPH",
    "GEO",
    "GRAPH",
    "MTRR",
    "ONTOLOGY_GRAPH",
    "OWL",
    "PROV",
    "RDF",
    "RDFS",
    "SH",
    "SOSA",
    "SSN",
    "XSD",
    "data_iri",
    "mission_graph",
]

MTRR_NS = "https://w3id.org/mtrr#"
MTRR = Namespace(MTRR_NS)
SOSA = Namespace("http://www.w3.org/ns/sosa/")
SSN = Namespace("http://www.w3.org/ns/ssn/")
GEO = Namespace("http://www.opengis.net/ont/geosparql#")
SH = Namespace("http://www.w3.org/ns/shacl#")

#: Base of every node the manager mints (reports, dispatches, inferred events, runs).
DATA = Namespace("https://w3id.org/mtrr/id/")
#: Base of the named graphs: one per mission, one for the fleet.
GRAPH = Namespace("https://w3id.org/mtrr/graph/")
FLEET_GRAPH = URIRef(GRAPH["fleet"])
#: The ontology (mtrr.ttl and its alignments), loaded by every station at start for queries to read.
ONTOLOGY_GRAPH = URIRef(GRAPH["ontology"])


def _part(value: str) -> str:
    # Percent-encode everything but unreserved characters: user-supplied ids (mission ids, msg_ids)
    # can hold any text, and the minted IRI must stay a valid IRI that cannot break out of a query.
    return quote(value, safe="-._~")


def mission_graph(mission_id: str) -> URIRef:
    """The named graph holding one mission: its plan, statuses, observations and inferred events."""
    return URIRef(f"{GRAPH}mission/{_part(mission_id)}")


def data_iri(kind: str, *parts: str) -> URIRef:
    """A deterministic IRI for a minted node, e.g. ``data_iri("sv", vehicle, msg_id)``.

    The same arguments always give the same IRI; each part is percent-encoded.
    """
    return URIRef(str(DATA) + "/".join([_part(kind), *(_part(p) for p in parts)]))


# --- Terms of the plan vocabulary (DESIGN.md: the input contract) and of the operational model. ---
# Classes
Vehicle = MTRR.Vehicle
AUV = MTRR.AUV
USV = MTRR.USV
Capability = MTRR.Capability
Mission = MTRR.Mission
MissionPlan = MTRR.MissionPlan
Action = MTRR.Action
HighLevelAction = MTRR.HighLevelAction
LowLevelAction = MTRR.LowLevelAction
TaskType = MTRR.TaskType
TaskStatusReport = MTRR.TaskStatusReport
StateVector = MTRR.StateVector
VehicleEventReport = MTRR.VehicleEventReport
InferredEvent = MTRR.InferredEvent
Dispatch = MTRR.Dispatch
MissionRun = MTRR.MissionRun

# Plan properties
codename = MTRR.codename
hasCapability = MTRR.hasCapability
maxDepth = MTRR.maxDepth
missionId = MTRR.missionId
hasPlan = MTRR.hasPlan
assignedVehicle = MTRR.assignedVehicle
referencePoint = MTRR.referencePoint
operatingArea = MTRR.operatingArea
hasAction = MTRR.hasAction
taskType = MTRR.taskType
assignedTo = MTRR.assignedTo
sequence = MTRR.sequence
parentAction = MTRR.parentAction
target = MTRR.target
speed = MTRR.speed
depth = MTRR.depth
altitude = MTRR.altitude
dependsOn = MTRR.dependsOn

# Report and state properties
reportedBy = MTRR.reportedBy
inMission = MTRR.inMission
aboutAction = MTRR.aboutAction
status = MTRR.status
progress = MTRR.progress
time = MTRR.time
msgId = MTRR.msgId
latitude = MTRR.latitude
longitude = MTRR.longitude
heading = MTRR.heading
battery = MTRR.battery
salinity = MTRR.salinity
temperature = MTRR.temperature
eventType = MTRR.eventType
severity = MTRR.severity
description = MTRR.description
currentState = MTRR.currentState
missionState = MTRR.missionState
taskState = MTRR.taskState
dispatchedAction = MTRR.dispatchedAction
dispatchedTo = MTRR.dispatchedTo
dispatchLevel = MTRR.dispatchLevel

# Individuals
OnboardPlanning = MTRR.OnboardPlanning
RUNNING = MTRR.RUNNING
COMPLETED = MTRR.COMPLETED
FAILED = MTRR.FAILED
ABORTED = MTRR.ABORTED

TASK_STATUSES = ("RUNNING", "COMPLETED", "FAILED", "ABORTED")

# --- Added with the ontology (issue 2: model and validation). Append-only block. ---
# Classes
Report = MTRR.Report
TaskStatus = MTRR.TaskStatus
MissionState = MTRR.MissionState
TaskState = MTRR.TaskState
PlanningVehicle = MTRR.PlanningVehicle
LegacyVehicle = MTRR.LegacyVehicle
ClearedEvent = MTRR.ClearedEvent
LowBattery = MTRR.LowBattery
OutOfOperatingArea = MTRR.OutOfOperatingArea
DepthLimitExceeded = MTRR.DepthLimitExceeded
LostContact = MTRR.LostContact
TaskOverdue = MTRR.TaskOverdue
PlumeDetected = MTRR.PlumeDetected
VehicleUnableToFulfill = MTRR.VehicleUnableToFulfill

# Properties
requiresCapability = MTRR.requiresCapability
requiresVehicleClass = MTRR.requiresVehicleClass  # an annotation property: its values are classes
runOf = MTRR.runOf
startedAt = MTRR.startedAt
endedAt = MTRR.endedAt
aboutVehicle = MTRR.aboutVehicle
basedOn = MTRR.basedOn
clearedAt = MTRR.clearedAt

# Capabilities
SideScanSonar = MTRR.SideScanSonar
MultibeamSonar = MTRR.MultibeamSonar
CTDSensor = MTRR.CTDSensor
AcousticRelay = MTRR.AcousticRelay
Camera = MTRR.Camera

# Task types
TRANSIT = MTRR.TRANSIT
SURVEY = MTRR.SURVEY
BATHYMETRY = MTRR.BATHYMETRY
HOVER = MTRR.HOVER
RELAY = MTRR.RELAY
SAMPLE_WATER = MTRR.SAMPLE_WATER
INSPECT = MTRR.INSPECT
GOTO_WAYPOINT = MTRR.GOTO_WAYPOINT
FOLLOW_ROW = MTRR.FOLLOW_ROW
SURFACE = MTRR.SURFACE

# Mission lifecycle states (model.MissionState value -> individual)
MissionActive = MTRR.MissionActive
MissionPaused = MTRR.MissionPaused
MissionCompleted = MTRR.MissionCompleted
MissionAborted = MTRR.MissionAborted
MissionFailed = MTRR.MissionFailed
MissionPartial = MTRR.MissionPartial
MISSION_STATES = {
    "ACTIVE": MissionActive,
    "PAUSED": MissionPaused,
    "COMPLETED": MissionCompleted,
    "PARTIAL": MissionPartial,
    "ABORTED": MissionAborted,
    "FAILED": MissionFailed,
}

# How each vehicle's plan ended in a finished mission (mtrr_kg/outcome.py)
VehicleOutcome = MTRR.VehicleOutcome
vehicleOutcome = MTRR.vehicleOutcome
outcomeOf = MTRR.outcomeOf
planOutcome = MTRR.planOutcome
tasksCompleted = MTRR.tasksCompleted
tasksAssigned = MTRR.tasksAssigned
PlanOutcome = MTRR.PlanOutcome
PLAN_OUTCOMES = {
    "COMPLETED": MTRR.PlanCompleted,
    "RECOVERED": MTRR.PlanRecovered,
    "FAILED": MTRR.PlanFailed,
    "ABORTED": MTRR.PlanAborted,
    "DROPPED": MTRR.PlanDropped,
}

# Task lifecycle states (model.TaskState value -> individual)
TaskPending = MTRR.TaskPending
TaskDispatched = MTRR.TaskDispatched
TaskRunning = MTRR.TaskRunning
TaskCompleted = MTRR.TaskCompleted
TaskFailed = MTRR.TaskFailed
TaskAborted = MTRR.TaskAborted
TaskSkipped = MTRR.TaskSkipped
TASK_STATES = {
    "PENDING": TaskPending,
    "DISPATCHED": TaskDispatched,
    "RUNNING": TaskRunning,
    "COMPLETED": TaskCompleted,
    "FAILED": TaskFailed,
    "ABORTED": TaskAborted,
    "SKIPPED": TaskSkipped,
}
# --- End of the issue-2 block. ---

# --- Added with the ontology (issue 2), second append: the state vector's track bucket index. ---
TrackBucket = MTRR.TrackBucket
trackBucket = MTRR.trackBucket

# --- Added with inference (issue 6). Append-only block. ---
batteryThreshold = MTRR.batteryThreshold
contactTimeout = MTRR.contactTimeout
mavlinkSystemId = MTRR.mavlinkSystemId
#: The inferred-event classes the rules raise (queries/rules/), by local name.
INFERRED_EVENT_CLASSES = {
    "LowBattery": LowBattery,
    "OutOfOperatingArea": OutOfOperatingArea,
    "DepthLimitExceeded": DepthLimitExceeded,
    "LostContact": LostContact,
    "TaskOverdue": TaskOverdue,
    "PlumeDetected": PlumeDetected,
    "VehicleUnableToFulfill": VehicleUnableToFulfill,
}

# --- Added with adaptation (issue 6): changes of a running mission's plan. Append-only block. ---
PlanChange = MTRR.PlanChange
Reassignment = MTRR.Reassignment
PlanEdit = MTRR.PlanEdit
changeOf = MTRR.changeOf
changeNumber = MTRR.changeNumber
fromVehicle = MTRR.fromVehicle
toVehicle = MTRR.toVehicle
editKind = MTRR.editKind
adaptationPolicy = MTRR.adaptationPolicy
reason = MTRR.reason
ManagerAgent = MTRR.Manager
OperatorAgent = MTRR.Operator

# --- Added with plan interchange (issue 17): imported plans. Append-only block. ---
duration = MTRR.duration
needsCapability = MTRR.needsCapability
PlanImport = MTRR.PlanImport
fileName = MTRR.fileName
sha256 = MTRR.sha256

# --- Added with the operator console (issue 19): the audit of operator commands. Append-only block. ---
OperatorCommand = MTRR.OperatorCommand
commandName = MTRR.commandName
commandVia = MTRR.commandVia
commandSucceeded = MTRR.commandSucceeded
commandResult = MTRR.commandResult
