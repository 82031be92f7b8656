#include "sparsemocap/version.hpp"

namespace sparsemocap {

const char* version() noexcept { return SPARSEMOCAP_VERSION; }

}  // namespace sparsemocap
