// Wavefront OBJ meshes (smpl/mesh_io.h, read by mvhr view): any bytes are read or refused naming the file.
#include "smpl/mesh_io.h"
#include "tests/fuzz/fuzz_common.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace mvhr;
  const std::string path = fuzz::write_file("input.obj", fuzz::as_text(data, size));
  fuzz::expect_clean(path, [&] { smpl::read_obj(path); });
  return 0;
}
