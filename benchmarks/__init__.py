"""Studies and timings (not part of the package); ``reference`` is the literal law the tests check the package against."""
