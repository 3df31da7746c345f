"""A plugin package for GEA Suite: the Corridor domain (``gea_plugin_demo.corridor``) and its
benchmarks block (``benchmarks.yaml``, named by the ``gea_suite.benchmarks`` entry point)."""
