"""Mapping: from depth frames to world points, maps and frontiers (plain functions; adapters beside)."""
