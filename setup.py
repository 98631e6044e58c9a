"""Builds the one compiled piece of RTNav: shm/_atomic (acquire/release atomics for the seqlocks)."""

from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension("shm._atomic", sources=["shm/_atomic.c"], extra_compile_args=["-O2", "-std=c11"]),
    ],
)
