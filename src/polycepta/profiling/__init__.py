"""The paper's efficiency table: every pipeline stage timed on its own over one sequence.

* :mod:`~polycepta.profiling.measure`: what is timed (``measure_throughput``);
* :mod:`~polycepta.profiling.machine`: CPU, versions, load and thread limits;
* :mod:`~polycepta.profiling.report`: the report's types, tables, markdown and JSON.

No data path is built in: the caller names the sequence (``polycepta bench SEQ``, or
``$POLYCEPTA_DATA``). Nothing is imported here.
"""
