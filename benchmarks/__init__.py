"""The benchmarks (installed as ``slungload_benchmarks``): ``bench`` (``slungload bench``, steps/s
against Gymnasium peers) and ``engines`` (numpy vs torch eager vs compiled); committed runs sit
beside them."""
