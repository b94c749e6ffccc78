"""The SPARQL endpoint of ``mtrr serve``: the live graph for analysts, while missions run.

Routes (docs/queries.md, "The SPARQL endpoint"):

- ``GET|POST /sparql`` — the SPARQL 1.1 Protocol query operation: ``query=`` in the URL (GET) or a form
  (POST ``application/x-www-form-urlencoded``), or the query as the body (POST
  ``application/sparql-query``); ``default-graph-uri``/``named-graph-uri`` pick graphs of the store.
  Results as SPARQL JSON, XML, CSV or TSV, graphs as Turtle, N-Triples, JSON-LD or RDF/XML, by the Accept
  header (or ``format=json|xml|csv|tsv|turtle|ntriples|jsonld|rdfxml``). ``GET /sparql`` without a
  query answers the service description.
- ``POST /sparql`` with ``update=`` or ``application/sparql-update`` — refused (403) unless the server
  runs with ``--sparql-update``, and then only with an operator token (``Authorization: Bearer TOKEN``).
- ``GET /sparql/graph?graph=IRI`` or ``?default`` — the Graph Store Protocol's read.
- ``GET /queries`` — the named queries and their parameters (JSON); ``GET /queries/{name}?param=value``
  runs one, with parameters written as a person writes them (``?vehicle=NTNU``, see
  :mod:`mtrr_kg.resolve`); ``format`` is the one reserved parameter name.

Every answer carries ``Access-Control-Allow-Origin: *`` (browser tools such as YASGUI can query it) and
``Cache-Control: no-store`` (the graph changes while a mission runs). Queries run in worker threads,
never on the event loop; see :mod:`mtrr_kg.web.sparql_protocol` for the limits.

- ``GET /sparql/stats`` — the admission control's counts and policy (JSON; :mod:`mtrr_kg.web.admission`).

Feature options (``WebSettings.options``): ``sparql_timeout`` (s), ``sparql_max_rows``, ``sparql_update``,
and the admission control's ``sparql_busy_queries``, ``sparql_busy_cpu`` (CPU s per s),
``sparql_busy_rate`` (journal entries per s), ``sparql_busy_duty`` (the history's share of time in
write transactions, 0–1) and ``sparql_admission`` (False: never held back).
"""

from __future__ import annotations

import asyncio
import functools
import json
import logging
import os
import sys
import threading
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, TypeVar

import anyio
import pyoxigraph as ox

from mtrr_kg.errors import MtrrError, QueryError
from mtrr_kg.web.admission import (
    DEFAULT_BUSY_DUTY,
    DEFAULT_BUSY_RATE,
    INTAKE_BUSY,
    QUEUE_FULL,
    SHUTDOWN_RETRY,
    SHUTTING_DOWN,
    Admission,
    AdmissionGate,
    HeldBack,
    IntakeSignal,
)
from mtrr_kg.web.sparql_protocol import (
    GRAPH_TYPES,
    Answer,
    EndpointLimits,
    ProtocolError,
    evaluate,
    graph_document,
    negotiate,
    offered_types,
    refuse_service,
    serialize,
)
from mtrr_kg.web.workers import QueryWorkers

if TYPE_CHECKING:
    from starlette.requests import Request
    from starlette.responses import Response
    from starlette.routing import BaseRoute

    from mtrr_kg.web.server import WebContext

log = logging.getLogger(__name__)

T = TypeVar("T")

MAX_BODY_BYTES = 1_000_000
SD = "http://www.w3.org/ns/sparql-service-description#"
FORMATS = "http://www.w3.org/ns/formats/"
_SD_FORMATS = (
    "SPARQL_Results_JSON",
    "SPARQL_Results_XML",
    "SPARQL_Results_CSV",
    "SPARQL_Results_TSV",
    "Turtle",
    "N-Triples",
    "JSON-LD",
    "RDF_XML",
)
CORS = {
    "Access-Control-Allow-Origin": "*",
    "Access-Control-Allow-Methods": "GET, POST, OPTIONS",
    "Access-Control-Allow-Headers": "Accept, Authorization, Content-Type",
    "Access-Control-Max-Age": "600",
}
_HEADERS = {"Access-Control-Allow-Origin": "*", "Cache-Control": "no-store", "Vary": "Accept"}


def limits_of(options: dict[str, Any]) -> EndpointLimits:
    """The endpoint's limits from ``WebSettings.options`` (defaults where an option is absent)."""
    limits = EndpointLimits()
    return EndpointLimits(
        timeout=float(options.get("sparql_timeout", limits.timeout)),
        max_rows=int(options.get("sparql_max_rows", limits.max_rows)),
    )


def admission_of(options: dict[str, Any]) -> Admission:
    """The admission policy from ``WebSettings.options`` (defaults where an option is absent)."""
    policy = Admission()
    return Admission(
        busy_running=int(options.get("sparql_busy_queries", policy.busy_running)),
        busy_cpu=float(options.get("sparql_busy_cpu", policy.busy_cpu)),
        enabled=bool(options.get("sparql_admission", policy.enabled)),
    )


def _error(
    status: int, message: str, hint: str | None = None, headers: dict[str, str] | None = None
) -> Response:
    from starlette.responses import PlainTextResponse

    text = message + (f"\nhint: {hint}" if hint else "") + "\n"
    return PlainTextResponse(text, status_code=status, headers={**_HEADERS, **(headers or {})})


def _guarded(handler: Callable[[Request], Any]) -> Callable[[Request], Any]:
    """Turn every refusal into a plain-text answer with its status; anything unexpected into a 500
    that names the failure (logged with its traceback, never sent)."""

    @functools.wraps(handler)
    async def run(request: Request) -> Response:
        try:
            response: Response = await handler(request)
            return response
        except ProtocolError as exc:
            extra = {"WWW-Authenticate": "Bearer"} if exc.status == 401 else None
            if exc.status == 405:
                extra = {"Allow": "POST"}
            if exc.retry_after is not None:
                extra = {"Retry-After": str(exc.retry_after)}
            return _error(exc.status, exc.message, exc.hint, extra)
        except MtrrError as exc:
            return _error(400, exc.message, exc.hint)
        except Exception as exc:  # a bug must not take the manager's web face down with it
            log.exception("SPARQL endpoint failed on %s", request.url.path)
            return _error(500, f"the endpoint failed: {type(exc).__name__}")

    return run


#: How much lower than the manager's threads the endpoint's workers run (Linux ``nice`` steps).
QUERY_NICENESS = 10
#: Worker threads of one endpoint (the ``max_running`` semaphore still caps evaluations).
MAX_WORKERS = 16


def _lower_priority() -> None:
    """Initializer of the endpoint's worker threads: run them ``QUERY_NICENESS`` below the caller.

    Why: on a station's few cores, analysts' queries compete for the CPU with the graph writer and
    the intake, which must keep up with the vehicles; the engine evaluates with the GIL released, so
    a niced worker yields the cores to the manager's threads whenever both are runnable (measured
    in docs/performance.md, "Issue 16"). Linux only: elsewhere a thread id is no process id, and the
    workers keep the manager's priority."""
    if sys.platform != "linux":
        return
    try:
        own = os.getpriority(os.PRIO_PROCESS, 0)
        os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), min(19, own + QUERY_NICENESS))
    except OSError:  # a sandbox that forbids it: run at the manager's priority
        log.debug("cannot lower the priority of the SPARQL worker threads", exc_info=True)


async def _in_worker(
    executor: QueryWorkers, limits: EndpointLimits, work: Callable[[], T], gate: AdmissionGate | None = None
) -> T:
    """``work()`` in one of the endpoint's worker threads, given up after the timeout (plus a grace
    second): a query not yet started is dropped; a running one stops on its own at its next check
    of the deadline. With ``gate``, the request first waits for its turn on the event loop (up to
    the timeout, which then does not count against the evaluation's); a query given no turn is
    refused with 503 and ``Retry-After`` (:func:`held_back_error`). After the workers shut down, the
    request is refused with 503 and its turn freed."""
    job: Callable[[], T] = work
    if gate is not None:
        try:
            charged = await gate.enter_async(limits.timeout)
        except HeldBack as exc:
            raise held_back_error(exc) from None
        job = functools.partial(gate.charged, charged, work)
    try:
        future = executor.submit(job)
    except RuntimeError:  # the workers are shut down: the server is stopping
        if gate is not None:
            gate.leave(charged, 0.0, gate.now())
        raise ProtocolError(503, "the SPARQL endpoint is stopping", retry_after=SHUTDOWN_RETRY) from None
    if gate is not None:
        # A job cancelled before it ran (timeout, client gone) never reaches gate.charged: free its turn.
        future.add_done_callback(lambda f: gate.leave(charged, 0.0, gate.now()) if f.cancelled() else None)
    with anyio.move_on_after(limits.timeout + 1.0) as scope:
        return await asyncio.wrap_future(future)
    future.cancel()
    assert scope.cancelled_caught
    raise ProtocolError(
        503,
        f"the query ran longer than the endpoint's limit of {limits.timeout:g} s",
        hint="narrow it (a time window, a LIMIT), or raise mtrr serve --sparql-timeout",
    )


def held_back_error(exc: HeldBack) -> ProtocolError:
    """The 503 answering a query the admission control gave no turn, saying why (``exc.reason``),
    with the ``Retry-After`` the gate computed for that reason."""
    waited = f"the query waited {exc.waited:.0f} s for a turn"
    if exc.reason == SHUTTING_DOWN:
        return ProtocolError(503, "the SPARQL endpoint is stopping", retry_after=exc.retry_after)
    if exc.blocker == INTAKE_BUSY:
        why = (
            "the station's intake is busy (analysts' queries are held back while the vehicles' "
            "reports are being written)"
        )
        hint = "or ask the operator about mtrr serve --sparql-busy-queries/--sparql-busy-cpu"
    else:
        why = "every evaluation slot is taken by running queries"
        hint = "or narrow long queries (a time window, a LIMIT)"
    if exc.reason == QUEUE_FULL:
        message = f"too many queries are waiting for a turn: {why}"
    else:
        message = f"{why}: {waited}"
    return ProtocolError(
        503, message, hint=f"try again in {exc.retry_after} s, {hint}", retry_after=exc.retry_after
    )


def _serialized(answer: Answer, accept: str | None, fmt: str | None) -> tuple[str, bytes]:
    """(media type, document) of ``answer`` for the Accept header or ``format=`` (in the worker: the
    conversion from the engine's TSV is CPU the admission control charges to the query)."""
    media = negotiate(accept, offered_types(answer.form), fmt)
    return media, serialize(answer, media)


def _response(media: str, body: bytes) -> Response:
    from starlette.responses import Response

    charset = "; charset=utf-8" if media.startswith("text/") else ""
    return Response(body, headers={**_HEADERS, "Content-Type": media + charset})


class Endpoint:
    """The routes' shared state: the station's graph store, the limits and who may update."""

    def __init__(self, ctx: WebContext) -> None:
        self.ctx = ctx
        self.graph = ctx.station.graph
        self.limits = limits_of(ctx.settings.options)
        self.allow_update = bool(ctx.settings.options.get("sparql_update", False))
        self.executor = QueryWorkers(MAX_WORKERS, "mtrr-sparql", initializer=_lower_priority)
        #: Analysts' queries wait here while the station's intake is busy (mtrr_kg/web/admission.py).
        self.intake = IntakeSignal(
            ctx.station,
            float(ctx.settings.options.get("sparql_busy_rate", DEFAULT_BUSY_RATE)),
            busy_duty=float(ctx.settings.options.get("sparql_busy_duty", DEFAULT_BUSY_DUTY)),
        )
        ctx.on_shutdown.append(self.intake.close)
        self.gate = AdmissionGate(self.limits.max_running, admission_of(ctx.settings.options), self.intake)
        # Waiting queries are released (503) as soon as the server is told to stop, before it waits
        # for open requests; on_shutdown again for servers that do not say (a test's client).
        ctx.on_stopping.append(self.gate.close)
        ctx.on_shutdown.append(self.gate.close)
        ctx.on_shutdown.append(lambda: self.executor.shutdown(wait=False, cancel_futures=True))

    # --- reading the request
    async def _body(self, request: Request) -> str:
        raw = await request.body()
        if len(raw) > MAX_BODY_BYTES:
            raise ProtocolError(413, f"the request body is larger than {MAX_BODY_BYTES} bytes")
        try:
            return raw.decode("utf-8")
        except UnicodeDecodeError:
            raise ProtocolError(400, "the request body is not UTF-8") from None

    async def _operation(self, request: Request) -> tuple[str, str | None, dict[str, list[str]]]:
        """(``query``/``update``/``description``, its text, the protocol parameters)."""
        from urllib.parse import parse_qs

        params = parse_qs(request.url.query, keep_blank_values=True)
        if request.method == "GET":
            if "update" in params:
                raise ProtocolError(405, "a SPARQL Update must be sent with POST, never GET")
            return self._pick(params, "query", description=True)
        content_type = request.headers.get("content-type", "")
        media, *rest = (part.strip().lower() for part in content_type.split(";"))
        charset = next((p.split("=", 1)[1].strip('"') for p in rest if p.startswith("charset=")), "utf-8")
        if charset not in ("utf-8", "utf8"):
            raise ProtocolError(415, f"charset {charset!r} is not accepted; send UTF-8")
        if media == "application/x-www-form-urlencoded":
            form = parse_qs(await self._body(request), keep_blank_values=True)
            for key, values in params.items():
                if key not in ("query", "update"):
                    form.setdefault(key, []).extend(values)
            if "query" in params or "update" in params:
                raise ProtocolError(400, "with a form POST, give query= or update= in the body only")
            if "query" in form and "update" in form:
                raise ProtocolError(400, "give either query= or update=, not both")
            return self._pick(form, "update" if "update" in form else "query")
        if media in ("application/sparql-query", "application/sparql-update"):
            if "query" in params or "update" in params:
                raise ProtocolError(400, f"with {media}, the operation is the body, not a URL parameter")
            kind = "query" if media.endswith("query") else "update"
            return kind, await self._body(request), params
        raise ProtocolError(
            415,
            f"cannot take a POST of {content_type or 'no content type'}",
            hint="send application/x-www-form-urlencoded (query=…), application/sparql-query "
            "or application/sparql-update",
        )

    @staticmethod
    def _pick(
        params: dict[str, list[str]], kind: str, description: bool = False
    ) -> tuple[str, str | None, dict[str, list[str]]]:
        values = params.get(kind, [])
        if len(values) > 1:
            raise ProtocolError(400, f"{kind}= is given {len(values)} times; send one operation")
        if not values:
            if description:
                return "description", None, params
            raise ProtocolError(400, f"the request has no {kind}=")
        return kind, values[0], params

    # --- routes
    async def sparql(self, request: Request) -> Response:
        from starlette.responses import Response

        if request.method == "OPTIONS":
            return Response(status_code=204, headers=CORS)
        kind, text, params = await self._operation(request)
        fmt = ",".join(params["format"]) if params.get("format") else None
        if kind == "description":
            media = negotiate(request.headers.get("accept"), list(GRAPH_TYPES), fmt)
            body = self._description(str(request.url.replace(query="")), GRAPH_TYPES[media])
            return Response(body, media_type=media, headers=_HEADERS)
        assert text is not None
        if kind == "update":
            return await self._update(request, text, params)
        default_graphs = params.get("default-graph-uri", [])
        named_graphs = params.get("named-graph-uri", [])
        accept = request.headers.get("accept")

        def run() -> tuple[str, bytes]:
            answer = evaluate(
                self.graph, text, self.limits, default_graphs=default_graphs, named_graphs=named_graphs
            )
            return _serialized(answer, accept, fmt)

        return _response(*await _in_worker(self.executor, self.limits, run, self.gate))

    async def _update(self, request: Request, text: str, params: dict[str, list[str]]) -> Response:
        from starlette.responses import Response

        if not self.allow_update:
            raise ProtocolError(
                403,
                "this endpoint is read-only: SPARQL Update is refused",
                hint="start mtrr serve with --sparql-update, and send an operator token",
            )
        scheme, _, presented = request.headers.get("authorization", "").partition(" ")
        operator = self.ctx.settings.tokens.who(presented.strip()) if scheme.lower() == "bearer" else None
        if operator is None:
            raise ProtocolError(401, "a SPARQL Update needs an operator token (Authorization: Bearer TOKEN)")
        if params.get("using-graph-uri") or params.get("using-named-graph-uri"):
            raise ProtocolError(400, "using-graph-uri/using-named-graph-uri are not supported")
        refuse_service(text)
        from mtrr_kg.store.terms import keywords

        if "LOAD" in keywords(text):
            raise ProtocolError(400, "LOAD is not allowed: this endpoint never fetches from other hosts")

        def run() -> None:
            try:
                self.graph.update(text)
                self.graph.flush()
            except QueryError as exc:
                raise ProtocolError(400, exc.message) from None

        await _in_worker(self.executor, self.limits, run)
        log.info("SPARQL update applied by operator %s", operator)
        return Response(status_code=204, headers=_HEADERS)

    def _description(self, url: str, fmt: ox.RdfFormat) -> bytes:
        service = ox.BlankNode("service")
        rdf_type = ox.NamedNode("http://www.w3.org/1999/02/22-rdf-syntax-ns#type")

        def sd(local: str) -> ox.NamedNode:
            return ox.NamedNode(SD + local)

        triples = [
            ox.Triple(service, rdf_type, sd("Service")),
            ox.Triple(service, sd("endpoint"), ox.NamedNode(url)),
            ox.Triple(service, sd("supportedLanguage"), sd("SPARQL11Query")),
        ]  # sd:BasicFederatedQuery is not claimed: SERVICE is refused
        if self.allow_update:
            triples.append(ox.Triple(service, sd("supportedLanguage"), sd("SPARQL11Update")))
        triples += [ox.Triple(service, sd("resultFormat"), ox.NamedNode(FORMATS + f)) for f in _SD_FORMATS]
        dataset = ox.BlankNode("dataset")
        default = ox.BlankNode("default")
        triples += [
            ox.Triple(service, sd("defaultDataset"), dataset),
            ox.Triple(dataset, rdf_type, sd("Dataset")),
            ox.Triple(dataset, sd("defaultGraph"), default),
            ox.Triple(default, rdf_type, sd("Graph")),
        ]
        store = getattr(self.graph, "store", None) if self.graph.embedded else None
        if isinstance(store, ox.Store):
            for n, name in enumerate(sorted(store.named_graphs(), key=str)):
                node = ox.BlankNode(f"g{n}")
                triples += [
                    ox.Triple(dataset, sd("namedGraph"), node),
                    ox.Triple(node, sd("name"), name),
                ]
        return ox.serialize(triples, format=fmt, prefixes={"sd": SD, "formats": FORMATS}) or b""

    async def graph_read(self, request: Request) -> Response:
        from starlette.responses import Response

        if request.method == "OPTIONS":
            return Response(status_code=204, headers=CORS)
        params = request.query_params
        names = params.getlist("graph")
        if ("default" in params) == bool(names) or len(names) > 1:
            raise ProtocolError(400, "give one graph=IRI, or default (GET /sparql/graph?default)")
        media = negotiate(
            request.headers.get("accept"), list(GRAPH_TYPES), ",".join(params.getlist("format"))
        )
        name = names[0] if names else None
        body = await _in_worker(
            self.executor,
            self.limits,
            lambda: graph_document(self.graph, name, media, self.limits),
            self.gate,
        )
        return _response(media, body)

    async def query_list(self, request: Request) -> Response:
        from starlette.responses import Response

        from mtrr_kg.queries import list_queries

        listed = [
            {
                "name": q.name,
                "form": q.form,
                "title": q.title,
                "description": q.description,
                "url": f"/queries/{q.name}",
                "params": [
                    {"name": p.name, "type": p.type, "optional": p.optional, "description": p.description}
                    for p in q.params
                ],
            }
            for q in list_queries()
            if not q.is_update
        ]
        return Response(json.dumps(listed, indent=2), media_type="application/json", headers=_HEADERS)

    async def named_query(self, request: Request) -> Response:
        from starlette.responses import Response

        from mtrr_kg.queries import load_query, resolve_params
        from mtrr_kg.store.binding import bind_into_where

        if request.method == "OPTIONS":
            return Response(status_code=204, headers=CORS)
        try:
            query = load_query(request.path_params["name"])
        except QueryError as exc:
            raise ProtocolError(404, exc.message, hint=exc.hint) from None
        if query.is_update:
            raise ProtocolError(403, f"{query.name} is an update; named updates are not served over HTTP")
        values: dict[str, object] = {}
        fmt = None
        for key in request.query_params:
            given = request.query_params.getlist(key)
            if key == "format":
                fmt = ",".join(given)
            elif len(given) > 1:
                raise ProtocolError(400, f"parameter {key!r} is given {len(given)} times")
            else:
                values[key] = given[0]

        accept = request.headers.get("accept")

        def run() -> tuple[str, bytes]:
            bindings = resolve_params(self.graph, query, values)
            text = bind_into_where(query.text, bindings) if bindings else query.text
            return _serialized(evaluate(self.graph, text, self.limits), accept, fmt)

        return _response(*await _in_worker(self.executor, self.limits, run, self.gate))

    async def stats(self, request: Request) -> Response:
        from starlette.responses import Response

        stats = {**self.gate.stats(), "journal_rate": round(self.intake.rate(), 1)}
        stats["busy_rate"] = self.intake.busy_rate
        stats["history_duty"] = round(self.intake.duty(), 3)
        stats["busy_duty"] = self.intake.busy_duty
        body = json.dumps(stats, indent=2)
        return Response(body, media_type="application/json", headers=_HEADERS)


def routes(ctx: WebContext) -> list[BaseRoute]:
    """The endpoint's routes for the station of ``ctx`` (mounted by :func:`mtrr_kg.web.server.create_app`)."""
    from starlette.routing import Route

    endpoint = Endpoint(ctx)
    both = ["GET", "POST", "OPTIONS"]
    return [
        Route("/sparql", _guarded(endpoint.sparql), methods=both),
        Route("/sparql/graph", _guarded(endpoint.graph_read), methods=["GET", "OPTIONS"]),
        Route("/sparql/stats", _guarded(endpoint.stats), methods=["GET"]),
        Route("/queries", _guarded(endpoint.query_list), methods=["GET"]),
        Route("/queries/{name:path}", _guarded(endpoint.named_query), methods=["GET", "OPTIONS"]),
    ]
