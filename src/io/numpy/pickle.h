// A restricted unpickler for NumPy object arrays such as CALVIN's auto_lang_ann.npy.
//
// ref: Python's pickletools — it understands the protocol 2-5 opcodes that plain data needs
// (None, bool, int, float, str, bytes, list, tuple, dict, the memo, frames) and resolves only
// the globals NumPy's ndarray, dtype and scalar pickles name:
//   numpy.core.multiarray._reconstruct, numpy._core.multiarray._reconstruct, numpy.ndarray,
//   numpy.dtype, numpy.core.multiarray.scalar, numpy._core.multiarray.scalar.
// Those are never called: REDUCE and BUILD on them rebuild arrays from their state tuple
// (version, shape, dtype, is_fortran, raw bytes or list of objects). Any other global (from
// builtins or anywhere else) and any other opcode is refused, so no code ever runs.
//
// Limitations: protocol 2 pickles of bytes go through _codecs.encode and are refused, as are
// protocol 5's out-of-band buffers and the numpy.core.numeric._frombuffer that NumPy uses for
// plain arrays pickled at protocol 5 (np.save always pickles at protocol 3).
#pragma once

#include <cstddef>
#include <filesystem>
#include <span>
#include <string>

#include "io/numpy/py_value.h"

namespace fibertune::numpy {

// Unpickles `bytes`. Every problem is a fibertune::Error with one line naming `label`:
// "refusing pickle global 'os.system' in LABEL: only ... are allowed", an unsupported opcode,
// stack underflow, a truncated pickle, a malformed array state, a reference cycle, nesting
// deeper than limits().pickle_max_depth, an array of more than limits().npy_max_dims
// dimensions, or more memory than the pickle's decode budget (core/limits.h) allows: every
// object, memo entry, str/bytes/array payload and converted value is charged to it before it is
// allocated, so neither long runs of one-byte opcodes nor shared references that expand the
// value tree can exhaust memory. Time is linear in the pickle plus what the budget admits
// (dict keys: n log n).
PyValue unpickle(std::span<const std::byte> bytes, const std::string& label);

// Decodes a whole .npy file with dtype '|O' (np.save(..., allow_pickle=True)) held in memory:
// the header, then the pickled array. Returns what the pickle holds: an object ndarray whose
// item() is the saved object.
PyValue decode_object_npy(std::span<const std::byte> bytes, const std::string& label);

// Reads such a file (label: the path).
PyValue read_object_npy(const std::filesystem::path& path);

}  // namespace fibertune::numpy
