"""Scenario files: the schema, overrides, the one build of the runtime objects, random fields and the built-in scenarios."""
