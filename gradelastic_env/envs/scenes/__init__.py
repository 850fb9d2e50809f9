"""Scene defaults (YAML package data), one file per scene."""
