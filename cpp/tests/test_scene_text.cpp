// Scene text the parser must take in linear time, and user text in messages (issue 24).
#include <grainca/scene.hpp>

#include <catch2/catch.hpp>

#include <algorithm>
#include <sstream>
#include <string>

using namespace grainca;

namespace {

const std::string base = "[lattice]\nnz = 4\nnx = 8\n[time]\ndt = 0.1\nend = 1.0\n[initial]\nkind = \"powerlaw\"\n";

std::size_t longest_line(const std::string& t) {
    std::size_t longest = 0, start = 0;
    for (std::size_t k = 0; k <= t.size(); ++k)
        if (k == t.size() || t[k] == '\n') {
            longest = std::max(longest, k - start);
            start = k + 1;
        }
    return longest;
}

std::string error_of(const std::string& text) {
    try {
        parse_scene_text(text);
    } catch (const SceneError& e) {
        return e.what();
    }
    return "";
}

}  // namespace

TEST_CASE("an array on one long line reaches toml11 on short lines, with the same values", "[scene]") {
    // toml11 reads the whole line of each value (for its comments): its work is the sum
    // of the lines' lengths over the values, so no line may grow with the array. The
    // times are whole steps of dt = 0.1 (issue 25 refuses a snapshot between two steps).
    std::string text = base + "[output]\nsnapshots = [";
    for (int k = 0; k < 50000; ++k) text += (k ? ", " : "") + std::to_string(k) + ".5";
    text += "]\n";
    const std::string t = detail::with_short_array_lines(text, "scene");
    CHECK(longest_line(text) > 400000);
    CHECK(longest_line(t) <= detail::array_line_bytes + 16);
    const Scene sc = parse_scene_text(text);
    REQUIRE(sc.output.snapshots.size() == 50000);
    CHECK(sc.output.snapshots[49999] == 49999.5);
    // Nested arrays, inline tables holding arrays, and commas in strings and comments.
    std::string odd = "x = [[1, 2], {a = [";
    for (int k = 0; k < 400; ++k) odd += "3, ";
    odd += "4]}, \"a, b, " + std::string(600, 'c') + "\", '" + std::string(600, ',') + "'] # , , ,\n[t]\ny = 1\n";
    const std::string u = detail::with_short_array_lines(odd, "scene");
    CHECK(u.find(std::string(600, 'c')) != std::string::npos);
    CHECK(u.find(std::string(600, ',')) != std::string::npos);
    std::istringstream as_written(odd);
    const TomlValue a = parse_toml_text(odd, "scene"),
                    b = toml::parse<toml::discard_comments, std::map, std::vector>(as_written, "scene");
    CHECK(a == b);
}

TEST_CASE("an inline table on a line too long to read in linear time is refused", "[scene]") {
    std::string text = base + "[output]\nx = {";
    for (int k = 0; k < 20000; ++k) text += (k ? ", " : "") + std::string("k") + std::to_string(k) + " = 1";
    text += "}\n";
    CHECK(error_of(text).find("an inline table on a line of more than 64 KiB") != std::string::npos);
}

TEST_CASE("keys and strings in messages are escaped and cut", "[scene]") {
    CHECK(detail::shown_key("D") == "D");
    CHECK(detail::shown_key(std::string("D\0x", 3)) == "\"D\\u0000x\"");
    CHECK(detail::shown_key("a.b") == "\"a.b\"");
    CHECK(error_of(base + "[mixing]\n\"D\\u0000x\" = 1\n") == "unknown key mixing.\"D\\u0000x\"");
    const std::string long_key(5000000, 'k');
    const std::string m = error_of(base + "[mixing]\n" + long_key + " = 1\n");
    CHECK(m.size() < 120);
    CHECK(m.find("(5000000 bytes)") != std::string::npos);
    // A cut never splits a UTF-8 character.
    std::string e;
    for (int k = 0; k < 40; ++k) e += "\xc3\xa9";  // é
    const std::string shown = detail::shown_key(e);
    CHECK(detail::utf8_error(shown) == std::string::npos);
    CHECK(error_of("description = \"a\\u0000b\"\n" + base).find("must not contain the character U+0000") != std::string::npos);
    const std::string choice = error_of(base + "order = \"" + std::string(100000, 'z') + "\"\n");
    CHECK(choice.size() < 200);
}

TEST_CASE("text that is not UTF-8 is refused naming where", "[scene]") {
    CHECK(detail::utf8_error("plain and \xc3\xa9t\xc3\xa9") == std::string::npos);
    CHECK(detail::utf8_error("a\xed\xa0\x80") == 1);   // a surrogate, U+D800
    CHECK(detail::utf8_error("ab\xc0\xaf") == 2);      // an overlong '/'
    CHECK(detail::utf8_error("\xf4\x90\x80\x80") == 0);  // past U+10FFFF
    CHECK(detail::utf8_error("x\xe2\x82") == 1);       // cut short
    CHECK(error_of(base + "[mixing]\nD = 1 # \xff\n") == "scene: not valid UTF-8 (byte 0xff at line 10, column 9)");
}
