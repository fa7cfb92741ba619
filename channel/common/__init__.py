"""The project's base layer: errors with their exit codes, seeded generators, and every typed message."""
