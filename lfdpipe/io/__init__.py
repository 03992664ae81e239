"""Readers and writers of raw logs, tables and artefacts."""
