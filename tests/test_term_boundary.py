"""The RDF-term boundary and the query-form guard: one set of rules (pyoxigraph's constructors) for
every term written into a text, and a parser (rdflib's) deciding what a text is.

The binder's injection tests are in ``tests/test_injection.py`` (hostile values through every path)
and ``tests/test_store_contract.py`` (the same binding on every back end)."""

from __future__ import annotations

import pyoxigraph as ox
import pytest
from hypothesis import given
from hypothesis import strategies as st
from rdflib import BNode, Literal, URIRef

from mtrr_kg.errors import QueryError
from mtrr_kg.store import rdfmap
from mtrr_kg.store.binding import bind, bind_into_where
from mtrr_kg.store.forms import projected_variables, query_form, syntax_error, uses_service
from mtrr_kg.store.graph import open_graph_store
from mtrr_kg.store.terms import check_iri, format_for_path, rdf_format, sparql_term


@given(st.text())
def test_the_hot_path_and_the_binder_escape_a_string_alike(text: str) -> None:
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        return  # lone surrogates are refused before they reach either
    assert rdfmap.string(text) == sparql_term(Literal(text))
    [quad] = ox.parse(f"<urn:s> <urn:p> {rdfmap.string(text)} .\n", format=ox.RdfFormat.N_TRIPLES)
    assert isinstance(quad.object, ox.Literal) and quad.object.value == text


@pytest.mark.parametrize(
    "value",
    ["urn:x:1", "https://example.org/é?a=1#f", "no-scheme", "http://a b", "http://a>b", "1x:y", "http://[x"],
)
def test_the_hot_path_and_the_binder_accept_the_same_iris(value: str) -> None:
    try:
        check_iri(value)
        accepted = True
    except QueryError:
        accepted = False
    assert rdfmap.is_iri(value) is accepted
    if accepted:
        assert rdfmap.iri(value) == sparql_term(URIRef(value)) == f"<{value}>"


def test_language_tags_are_normalised_and_bound_blank_nodes_refused() -> None:
    assert sparql_term(Literal("x", lang="en-GB")).lower() == '"x"@en-gb'
    with pytest.raises(QueryError, match="blank node"):
        sparql_term(BNode("b1"))
    assert sparql_term(BNode("b1"), allow_bnode=True) == "_:b1"
    with pytest.raises(QueryError, match="only IRIs and literals"):
        bind("SELECT ?s WHERE { ?s ?p ?o }", {"s": BNode("b1")})


@pytest.mark.parametrize(
    ("text", "form"),
    [
        ("SELECT ?s WHERE { ?s ?p 'DELETE' } # INSERT DATA", "SELECT"),
        ('PREFIX drop: <urn:x:> ASK { ?s drop:all "; CLEAR ALL" }', "ASK"),
        ("CONSTRUCT WHERE { ?s ?p ?o }", "CONSTRUCT"),
        ("DESCRIBE <urn:x>", "DESCRIBE"),
        ("SELECT * WHERE { ?s ?p ?o } ; DROP ALL", "UPDATE"),
        ("# SELECT\nCLEAR ALL", "UPDATE"),
        ("WITH <urn:g> DELETE { ?s ?p ?o } WHERE { ?s ?p ?o }", "UPDATE"),
        ("SELECT ?x WHERE { ?x ?p }", "UPDATE"),  # no query: never taken for a read
        ("SELECT * {" * 3000, "UPDATE"),  # nesting deep enough to exhaust a recursive parser
    ],
)
def test_the_form_is_the_parsers(text: str, form: str) -> None:
    assert query_form(text) == form


def test_a_text_that_does_not_parse_says_where() -> None:
    assert syntax_error("SELECT * WHERE { ?s ?p ?o } ; DROP ALL") is not None
    assert "col" in (syntax_error("SELECT ?x WHERE { ?x ?p }") or "")
    assert syntax_error("DROP ALL") is None


def test_service_is_found_wherever_the_grammar_puts_it_and_nowhere_else() -> None:
    assert uses_service("SELECT * { ?s ?p ?o OPTIONAL { SERVICE SILENT <http://x/> { ?s ?p ?q } } }")
    assert uses_service("DELETE { ?s ?p ?o } WHERE { service <http://x/> { ?s ?p ?o } }")
    assert not uses_service('SELECT * { ?s ?p "SERVICE <http://x/>" } # SERVICE')
    assert uses_service("SELECT * { SERVICE <http://x/> { ?s ?p ?o } ")  # unparsable: errs on refusing


def test_projected_variables_come_from_the_projection() -> None:
    text = "SELECT ?a (COUNT(?b) AS ?n) ?c WHERE { ?a ?b ?c { SELECT ?z WHERE { ?z ?y ?x } } } GROUP BY ?a ?c"
    assert projected_variables(text) == ("a", "n", "c")
    assert projected_variables("SELECT * { ?s ?p ?o }") is None
    assert projected_variables("ASK { ?s ?p ?o }") is None


def test_the_embedded_store_refuses_an_update_on_the_read_path_without_running_it() -> None:
    store = open_graph_store("memory:")
    store.update("INSERT DATA { GRAPH <urn:g> { <urn:a> <urn:b> <urn:c> } }")
    for text in ("DROP ALL", "SELECT * { ?s ?p ?o } ; DROP ALL", "ASK { ?s ?p ?o }"):
        with pytest.raises(QueryError, match="expected a SELECT query"):
            store.select(text)
    assert store.count() == 1


def test_binding_substitutes_inside_the_pattern_and_joins_values_outside() -> None:
    text = bind_into_where("SELECT ?v WHERE { OPTIONAL { ?v <urn:p> ?o } }", {"v": URIRef("urn:x")})
    assert "<urn:x> <urn:p>" in text and "VALUES (?v) { (<urn:x>) }" in text


def test_formats_are_pyoxigraphs() -> None:
    assert rdf_format("ttl").media_type == ox.RdfFormat.TURTLE.media_type
    assert rdf_format("nq").datasets and not rdf_format("turtle").datasets
    assert format_for_path("x/plan.TTL").name == "turtle"
    assert format_for_path("onto.owl").name == "xml"
    assert format_for_path("dump.nquads").name == "nquads"
    assert format_for_path("data.jsonld").ox_format is ox.RdfFormat.JSON_LD
    with pytest.raises(Exception, match="give --format"):
        format_for_path("notes.n3")  # pyoxigraph knows N3; the stores do not load it


def test_every_shipped_query_declares_the_kind_its_text_parses_as() -> None:
    from mtrr_kg.named_queries import list_queries, parse_query

    for query in list_queries():  # loaded trusting the declared kind (no parse at load)
        assert (query_form(query.text) == "UPDATE") is query.is_update, query.name
        checked = parse_query(query.text, query.name, query.source)  # the same, parsed
        assert checked.is_update is query.is_update and checked.params == query.params
