"""cosim.xmlattr.quoteattr gives what the standard library's xml.sax.saxutils.quoteattr gives."""

from xml.sax.saxutils import quoteattr as reference

from hypothesis import given
from hypothesis import strategies as st

from cosim.xmlattr import quoteattr

SPECIAL = st.sampled_from(list("&<>\"'\n\r\t;#") + ["&amp;", "&quot;", "é", "\u2028"])


@given(st.lists(st.one_of(SPECIAL, st.text(max_size=5)), max_size=12).map("".join))
def test_it_quotes_as_the_standard_library(value):
    assert quoteattr(value) == reference(value)


def test_the_three_ways_of_quoting():
    assert quoteattr("a<b & c") == '"a&lt;b &amp; c"'
    assert quoteattr('say "hi"') == "'say \"hi\"'"
    assert quoteattr("it's \"x\"") == '"it\'s &quot;x&quot;"'
    assert quoteattr("1\n2\t3\r") == '"1&#10;2&#9;3&#13;"'
