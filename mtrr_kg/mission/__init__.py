"""The MTRR activities, one room each, over one state object and one bundle of ports.

======================  =================================================================
room                    the question it answers
======================  =================================================================
:mod:`.start`           a mission starts: validate, availability, store, first dispatch
:mod:`.dispatch`        what is sent next; the ``mtrr:dependsOn`` holds
:mod:`.reports`         a task status, a state vector or an event arrives (the gate first)
:mod:`.control`         the operator aborts, pauses, resumes; a mission ends, its outcome
:mod:`.proposals`       a vehicle's undone work is proposed and reassigned
:mod:`.changes`         a plan change (edit or reassignment) is validated and applied
:mod:`.restore`         the manager restarts
:mod:`.fleet`           the fleet registry, availability, waits for REPORT_STATE answers
:mod:`.events`          the rules raise or clear an inferred event
======================  =================================================================

:mod:`.state` holds what the rooms share (:class:`~.state.Book`), :mod:`.ports` every side
effect they may cause (:class:`~.ports.Ports`); rooms are plain functions over the two, so a test
builds both and calls one room, without threads or sockets. :mod:`.front` is the small class that
holds the lock and exposes the public API (``mtrr_kg.manager`` re-exports it). This package imports
nothing on its own: import the room you need.
"""
