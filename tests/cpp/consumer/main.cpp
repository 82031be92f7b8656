// Uses the installed public headers and library only (no nanoflann, no
// source tree). Exit code 0 on success.
#include <cstdio>
#include <string>
#include <vector>

#include "sparsemocap/database.hpp"
#include "sparsemocap/errors.hpp"
#include "sparsemocap/knn.hpp"
#include "sparsemocap/npy.hpp"
#include "sparsemocap/reconstructor.hpp"
#include "sparsemocap/version.hpp"

int main() {
  int failures = 0;
  auto check = [&](bool ok, const char* what) {
    if (!ok) {
      std::fprintf(stderr, "consumer: FAILED %s\n", what);
      ++failures;
    }
  };

  check(std::string(sparsemocap::version()) == SPARSEMOCAP_VERSION, "version");

  const std::vector<float> rows = {0, 0, 0, 1, 0, 0, 0, 2, 0, 0, 0, 3};  // 4 rows of 3
  sparsemocap::KdTree tree(rows.data(), 4, 3);
  const float q[3] = {0.9f, 0.0f, 0.0f};
  const auto hits = tree.query(q, 2);
  check(hits.size() == 2 && hits[0].index == 1 && hits[1].index == 0, "k-NN");

  check(sparsemocap::sha256_hex("abc", 3) ==
            "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad",
        "sha256");

  // The pipeline's one set of defaults, as installed.
  const sparsemocap::ReconstructorConfig config;
  config.validate();
  check(config.k == 1024 && config.graph.window == 8 && config.graph.max_step == 2 && config.blend == 64 &&
            config.sensors == sparsemocap::default_sensors(),
        "ReconstructorConfig defaults");
  check(config.effective().blend == config.blend, "select keeps blend");

  try {
    sparsemocap::Database::open("/nonexistent/sparsemocap-db");
    check(false, "Database::open refuses a missing directory");
  } catch (const sparsemocap::DatabaseError&) {
  }

  if (failures == 0) std::printf("consumer: ok (sparsemocap %s)\n", sparsemocap::version());
  return failures == 0 ? 0 : 1;
}
