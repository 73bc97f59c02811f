"""Scenario files and short scripts (installed with the package as ``fleet.demos_data``)."""
