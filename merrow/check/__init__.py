"""Offline trajectory checks: case suites run in the closed-loop simulator, judged against criteria.

:mod:`merrow.check.case` holds the records every piece speaks (a case to run, the
criteria it was judged on, its result); the suite file expands into cases, a runner
flies each case, an executor runs many (local worker processes or a Dask cluster) and
the reports turn the results into JSON, JUnit XML, Markdown and HTML.
"""
