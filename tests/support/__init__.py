"""Test support code that is not part of the installed packages: harnesses and generators that tests and
scripts share.

Tests import it as ``support`` (pytest puts tests/ on ``sys.path``, as for ``convert_helpers``); a script
inserts the repository's tests/ folder into ``sys.path`` first.
"""
