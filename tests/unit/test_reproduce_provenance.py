"""The host a reproduction ran on, as provenance.json records it."""

from __future__ import annotations

from crover_opt.reproduce.provenance import VECTOR_FEATURES, blas_kernels, cpu_description

CPUINFO = """processor\t: 0
vendor_id\t: AuthenticAMD
model name\t: AMD EPYC 9B14
flags\t\t: fpu sse sse2 sse4_1 sse4_2 avx fma avx2 avx512f avx512dq avx512bw avx512vl

processor\t: 1
model name\t: AMD EPYC 9B14
flags\t\t: fpu sse sse2
"""


def test_cpu_description_reads_the_first_processor():
    cpu = cpu_description(CPUINFO)
    assert cpu["model"] == "AMD EPYC 9B14"
    # in VECTOR_FEATURES' order, only those the first processor lists
    assert cpu["vector_features"] == ["sse4_2", "avx", "avx2", "fma", "avx512f", "avx512dq",
                                      "avx512vl"]


def test_cpu_description_without_avx512_or_flags():
    text = "model name : Some CPU\nflags : sse4_2 avx avx2 fma\n"
    assert cpu_description(text) == {"model": "Some CPU",
                                     "vector_features": ["sse4_2", "avx", "avx2", "fma"]}
    assert cpu_description("model name : X\n") == {"model": "X", "vector_features": None}
    assert set(VECTOR_FEATURES) >= {"avx2", "avx512f"}


def test_cpu_description_of_this_host_is_well_formed():
    cpu = cpu_description()
    assert set(cpu) == {"model", "vector_features"}
    assert cpu["vector_features"] is None or set(cpu["vector_features"]) <= set(VECTOR_FEATURES)


def test_blas_kernels_name_each_loaded_blas_and_its_kernels():
    kernels = blas_kernels()
    assert kernels, "numpy and scipy load a BLAS"
    for k in kernels:
        assert set(k) == {"api", "architecture", "version"} and k["api"]
