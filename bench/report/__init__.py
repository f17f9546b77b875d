"""A sweep's reports from its run records: the records, tables, figures and their
assembly, the index."""
