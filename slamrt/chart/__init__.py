"""Reading, checking and building statecharts (the only package that imports statemachine)."""
