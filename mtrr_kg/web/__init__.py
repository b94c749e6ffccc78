"""The station's HTTP face: one ASGI application served by ``mtrr serve`` (``--http HOST:PORT``).

:mod:`mtrr_kg.web.server` builds the Starlette application and runs it on uvicorn in a thread of the
manager's process. Each feature (the SPARQL endpoint, the operator console) lives in a module of this
package with a ``routes(ctx)`` function; the server mounts every such module listed in
:data:`mtrr_kg.web.server.ROUTE_MODULES` that is installed. Features observe the manager (notification
sinks) and read the stores; they never poll.
"""
