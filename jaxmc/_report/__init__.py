"""Implementation of `jaxmc.report`: timing, result conversion, records, the study, output."""
