"""Importable test support modules (plugins that worker processes must find too)."""
