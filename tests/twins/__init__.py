"""Plain numpy twins of compiled library code: the tests' oracles."""
