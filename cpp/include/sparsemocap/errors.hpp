// The exception hierarchy of the C++ library.
//
//   sparsemocap::Error            (std::runtime_error)  any error of the library
//   ├── sparsemocap::InvalidArgument   a bad argument: empty data, k out of range,
//   │                                  NaN/inf, dimension mismatch, unknown name
//   ├── sparsemocap::FormatError       a malformed file (JSON text, .npy header)
//   ├── sparsemocap::DatabaseError     a motion database that is missing, damaged
//   │                                  or does not match its manifest
//   ├── sparsemocap::SensorError       a sensor stream that cannot be used (no
//   │                                  valid sample yet, unknown sensor)
//   └── sparsemocap::ReconstructionError  reconstruction cannot proceed (a bad
//                                      ReconstructorConfig field, concurrent use)
//
// Messages are complete sentences fragments meant for users: a file error
// starts with the file path, "path: reason". The Python module maps them to
// sparsemocap.errors.DatabaseError, SensorError, ReconstructionError,
// _core.InvalidArgumentError (a subclass of both SparsemocapError and
// ValueError) and SparsemocapError.
#pragma once

#include <stdexcept>
#include <string>

namespace sparsemocap {

/// Base class of every exception thrown by the library.
class Error : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// An argument is out of its domain (the C++ counterpart of ValueError).
class InvalidArgument : public Error {
 public:
  using Error::Error;
};

/// A file is not well formed (JSON syntax, .npy header). The message starts
/// with the file name when it is known.
class FormatError : public Error {
 public:
  using Error::Error;
};

/// A motion database is missing, damaged or inconsistent with its manifest.
/// The message names the offending file and the reason.
class DatabaseError : public Error {
 public:
  using Error::Error;
};

/// A sensor stream cannot be used (e.g. no sensor has delivered a sample).
class SensorError : public Error {
 public:
  using Error::Error;
};

/// Reconstruction cannot proceed: a bad ReconstructorConfig field (the
/// message names it), a Reconstructor used from two threads at once.
class ReconstructionError : public Error {
 public:
  using Error::Error;
};

}  // namespace sparsemocap
