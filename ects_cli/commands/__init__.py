"""Click commands that live beside their tasks (registered by ects_cli.cli)."""
