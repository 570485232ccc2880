"""Multi-step jobs the CLI runs, each one call: :mod:`.develop` (settings + batch development, threads
or Dask), :mod:`.radiance` (run folders: poses → train → render / refocus / re-expose),
:mod:`.simulate` (image or scene → DNG burst) and :mod:`.demo` (the built-in default, end to end).

Workflows use every library package (``capture``, ``isp``, ``calibration``, ``radiance``, ``sim``);
no library package imports a workflow.
"""
