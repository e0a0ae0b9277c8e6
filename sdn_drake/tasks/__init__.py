"""End-to-end pipelines called by the CLI."""
