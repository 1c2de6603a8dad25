"""One line for a library's exception.

Every error the ``cogvla`` command line reports is one line naming the file or field (issue 26;
docs/reliability.md). Where a library raises something long (orbax's and tensorstore's ~150-line
messages for a damaged checkpoint, a protobuf ParseError for a damaged ``dataset_info.json``,
TensorFlow's ``{{function_node ...}}`` prefixes), ``one_line`` is what goes inside the message.
No imports beyond the standard library: every layer may use it.
"""

from __future__ import annotations

import re

# TensorFlow's op-wrapper noise around the message it wraps
_TF_NOISE = re.compile(r"\{\{function_node [^}]*\}\}\s*|\s*\[Op:\w+\]( name: ?\S*)?")


def one_line(e: BaseException, limit: int = 240) -> str:
    """``"Type: message"`` of ``e`` on one line (whitespace runs, newlines included, become one
    space; TensorFlow's op wrappers dropped), cut to ``limit`` characters with " ..." after a cut."""
    msg = " ".join(_TF_NOISE.sub(" ", f"{type(e).__name__}: {e}").split())
    return msg if len(msg) <= limit else msg[:limit] + " ..."
