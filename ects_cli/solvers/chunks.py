"""The block size of the serial batched kernels' scratch buffers, written once.

A serial kernel over Q problems (``_lm_kernel``, ``_linear_kernel``, ``_boxes_kernel``,
``_ects_kernel``, the certificate's pair bounds) allocates its scratch arrays once per
block of ``PROBLEM_BLOCK`` problems rather than once per problem: an allocation costs about
as much as a small problem's solve, and one block's buffers stay small enough to live in
cache. 64 is a round number in that range; the results do not depend on it (each problem
overwrites the scratch it uses).
"""

#: problems per block of a serial kernel's scratch buffers
PROBLEM_BLOCK = 64
