"""Readers and writers: files <-> Scene. The only place that touches model files."""
