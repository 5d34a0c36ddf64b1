// A fresh directory under /tmp for one test, removed with everything in it when the
// test ends (passed or failed), so that no test leaves files behind. Used by the
// sweep tests (cpp/tests/) and the io tests (cpp/tests/io/common.hpp).
#pragma once

#include <catch2/catch.hpp>

#include <cstdlib>
#include <fstream>
#include <string>
#include <unistd.h>

namespace grainca::test {

struct TempDir {
    std::string path;
    TempDir() {
        char tmpl[] = "/tmp/grainca-test-XXXXXX";
        const char* p = ::mkdtemp(tmpl);
        REQUIRE(p != nullptr);
        path = p;
    }
    ~TempDir() { std::system(("rm -rf '" + path + "'").c_str()); }
    TempDir(const TempDir&) = delete;
    TempDir& operator=(const TempDir&) = delete;
    // Writes `text` to the file `name` in the directory; returns its path.
    std::string write(const std::string& name, const std::string& text) const {
        const std::string p = path + "/" + name;
        std::ofstream(p) << text;
        return p;
    }
};

}  // namespace grainca::test
