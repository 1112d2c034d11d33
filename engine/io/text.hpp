// Numbers as text: the one definition for case error messages (io/case.cpp), the XDMF index's
// times (io/snapshot.cpp) and anything else that prints a double a reader must get back exactly.
#pragma once

#include <string>

namespace sph::io {

// The shortest text that reads back to the same double ("0.1", not "0.10000000000000001"), as
// std::to_chars writes it.
std::string exact_double(double v);

}  // namespace sph::io
