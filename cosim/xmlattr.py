"""An XML attribute value, quoted: what xml.sax.saxutils.quoteattr gives, without its import.

xml.sax.saxutils imports urllib.request, and with it http.client and the email package: 10-30 ms
of every cosim run's start (python -X importtime), for the one function that writes the vType
attributes of the additional file (cosim.sumo.additional, cosim.road.ring_traffic).  The same
replacements in the same order (the standard library's, Lib/xml/sax/saxutils.py), checked against
it on arbitrary text in tests/test_xmlattr.py.
"""

from __future__ import annotations

_ESCAPES = (("&", "&amp;"), (">", "&gt;"), ("<", "&lt;"), ("\n", "&#10;"), ("\r", "&#13;"), ("\t", "&#9;"))


def quoteattr(value: str) -> str:
    """`value` escaped (&, <, >, and newline, carriage return and tab as character references) and
    quoted: in double quotes, or in single quotes when it holds a double quote and no single one,
    else in double quotes with its double quotes as &quot;."""
    for char, ref in _ESCAPES:
        value = value.replace(char, ref)
    if '"' not in value:
        return f'"{value}"'
    if "'" not in value:
        return f"'{value}'"
    return '"' + value.replace('"', "&quot;") + '"'


__all__ = ["quoteattr"]
