"""XML from untrusted files, parsed without DTDs, entities or network access.

Expat itself never fetches external entities unless asked to, but it does expand internal entities
(the "billion laughs"). Mission files never need a DTD, so any document type declaration or entity
declaration is refused outright, before expansion can start.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from typing import Any
from xml.parsers import expat

from mtrr_kg.errors import InputError

__all__ = ["parse_xml"]


class _Refused(Exception):
    pass


def parse_xml(data: bytes, label: str) -> tuple[ET.Element, list[str]]:
    """The root element of ``data``, and the text of its comments (tools sign their files in one).

    Raises:
        InputError: naming ``label``: not well-formed XML (with line and column), or a DTD or entity
            declaration (refused: a mission file has no use for one).
    """
    builder = ET.TreeBuilder()
    parser = expat.ParserCreate()
    comments: list[str] = []

    def refuse(*_args: Any) -> None:
        raise _Refused

    parser.StartDoctypeDeclHandler = refuse
    parser.EntityDeclHandler = refuse
    parser.UnparsedEntityDeclHandler = refuse
    parser.ExternalEntityRefHandler = refuse  # type: ignore[assignment]
    parser.StartElementHandler = lambda tag, attrs: builder.start(tag, attrs)
    parser.EndElementHandler = lambda tag: builder.end(tag)
    parser.CharacterDataHandler = lambda text: builder.data(text)
    parser.CommentHandler = comments.append
    parser.buffer_text = True
    try:
        parser.Parse(data, True)
    except _Refused:
        raise InputError(
            f"{label}: the XML declares a document type or entities, which are refused "
            "(a mission file needs neither)"
        ) from None
    except LookupError as exc:  # an XML declaration naming an unknown encoding
        raise InputError(f"{label}: the XML declaration names an unknown encoding ({exc})") from None
    except expat.ExpatError as exc:
        raise InputError(
            f"{label}: not well-formed XML, line {exc.lineno}, column {exc.offset}: "
            f"{expat.ErrorString(exc.code)}"
        ) from None
    return builder.close(), comments
