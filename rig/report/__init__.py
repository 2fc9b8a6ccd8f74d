"""Presentation shared by both pipelines: text tables, CSV and JSON, PNG plots."""
