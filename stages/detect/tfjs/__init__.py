"""Run a TF.js graph model (model.json + weight shards) on PyTorch: no TensorFlow and no Node at run time.

`GraphModel.load` parses the GraphDef topology and the weights manifest and compiles every node once
into a closure; `run` executes only the subgraph the requested outputs need, in topological order,
under `torch.inference_mode()`, freeing each intermediate after its last use.

Layout: TF graphs are NHWC. Rank-4 float inputs are permuted to NCHW once (a view: memory stays
NHWC, i.e. torch's channels_last) and every value carries an `nchw` flag; convs, pools, resizes,
element-wise ops, spatial means and channel concats work on NCHW directly, every other op sees the
TF layout. Outputs are returned in the TF.js layouts.

Semantics follow the TF kernels as TF.js implements them: SAME padding puts the odd pixel at the
bottom/right, max-pool pads with -inf, ResizeBilinear implements the legacy (`src = dst * in/out`),
align_corners and half_pixel_centers modes by hand, FloorDiv/FloorMod floor, TopKV2 breaks ties
by the lower index, StridedSlice honours all five masks.

Limits (a UserError at load names the node): NHWC only; conv filters and biases must be
constants; GatherV2 with batch_dims 0; TopKV2 always returns its values sorted. Numerics are
float32 like TF.js, but convs accumulate in another order (oneDNN vs TF.js's loops), so outputs
agree to float32 rounding grown through the net, not bit for bit.
"""

from stages.detect.tfjs.graph import GraphModel
from stages.detect.tfjs.kernels import resize_bilinear, same_pads, strided_slice, top_k
from stages.detect.tfjs.weights import decode_weights, read_model_files

__all__ = ["GraphModel", "decode_weights", "read_model_files", "resize_bilinear", "same_pads", "strided_slice",
           "top_k"]
