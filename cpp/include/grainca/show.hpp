// How the engine writes values and names for people and for its own files: a number
// as the shortest decimal that reads back as itself (the canonical scene text, the
// sweep index, messages that must be exact), and "did you mean" for a misspelt name
// (scene keys and tables, the executable's options and commands).
#pragma once

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <vector>

namespace grainca {

namespace detail {

// The shortest decimal that reads back as x, written as Python's repr writes it:
// fixed notation from 1e-4 to 1e16 ("1000.0", "0.001"), else an exponent ("1e-05").
// Always a TOML float (it has a "." or an exponent).
inline std::string exact_number(double x) {
    if (std::isnan(x)) return "nan";
    if (std::isinf(x)) return x > 0 ? "inf" : "-inf";
    char buf[64];
    int prec = 1;
    for (; prec <= 17; ++prec) {
        std::snprintf(buf, sizeof buf, "%.*g", prec, x);
        if (std::strtod(buf, nullptr) == x) break;
    }
    std::string s = buf;
    const auto e = s.find('e');
    if (e != std::string::npos) {
        const int exp = std::atoi(s.c_str() + e + 1);
        if (exp >= -4 && exp < 16) {
            std::snprintf(buf, sizeof buf, "%.*f", std::max(0, prec - 1 - exp), x);
            s = buf;
        }
    }
    if (s.find_first_of(".e") == std::string::npos) s += ".0";
    return s;
}

// Edits (insert, delete, substitute, swap two neighbours) from a to b, letters
// compared without case.
inline std::size_t edit_distance(const std::string& a, const std::string& b) {
    const auto low = [](char c) { return static_cast<char>(std::tolower(static_cast<unsigned char>(c))); };
    const std::size_t n = a.size(), m = b.size();
    std::vector<std::vector<std::size_t>> d(n + 1, std::vector<std::size_t>(m + 1, 0));
    for (std::size_t i = 0; i <= n; ++i) d[i][0] = i;
    for (std::size_t j = 0; j <= m; ++j) d[0][j] = j;
    for (std::size_t i = 1; i <= n; ++i)
        for (std::size_t j = 1; j <= m; ++j) {
            const std::size_t cost = low(a[i - 1]) == low(b[j - 1]) ? 0 : 1;
            d[i][j] = std::min({d[i - 1][j] + 1, d[i][j - 1] + 1, d[i - 1][j - 1] + cost});
            if (i > 1 && j > 1 && low(a[i - 1]) == low(b[j - 2]) && low(a[i - 2]) == low(b[j - 1]))
                d[i][j] = std::min(d[i][j], d[i - 2][j - 2] + 1);
        }
    return d[n][m];
}

}  // namespace detail

// The candidate `word` most likely misspells ("" if none is close): the fewest edits,
// at most one per three letters (at least one), the first such in `candidates`. Long
// words (a pasted line) are not compared.
inline std::string closest_name(const std::string& word, const std::vector<std::string>& candidates) {
    if (word.empty() || word.size() > 64) return "";
    const std::size_t limit = std::max<std::size_t>(1, word.size() / 3);
    std::string best;
    std::size_t best_d = limit + 1;
    for (const std::string& c : candidates) {
        if (c == word || c.size() > 64) continue;
        const std::size_t d = detail::edit_distance(word, c);
        if (d < best_d) best = c, best_d = d;
    }
    return best;
}

// " (did you mean X?)", with X as `show` writes the candidate, or "" if none is close.
template <class Show>
std::string did_you_mean(const std::string& word, const std::vector<std::string>& candidates, Show show) {
    const std::string c = closest_name(word, candidates);
    return c.empty() ? "" : " (did you mean " + show(c) + "?)";
}
inline std::string did_you_mean(const std::string& word, const std::vector<std::string>& candidates) {
    return did_you_mean(word, candidates, [](const std::string& c) { return c; });
}

// TOML text (as toml11 prints it) with every float rewritten as exact_number writes
// it: "0.2", not "0.20000000000000001". Strings and keys are left as they are; a
// float is a bare token that reads whole as a number and has a "." or an exponent.
inline std::string shortest_floats(const std::string& text) {
    std::string out;
    out.reserve(text.size());
    const auto token_char = [](char c) {
        return std::isalnum(static_cast<unsigned char>(c)) || c == '_' || c == '+' || c == '-' || c == '.' || c == ':';
    };
    for (std::size_t k = 0; k < text.size();) {
        const char c = text[k];
        if (c == '"' || c == '\'') {  // a string, copied as it is
            const bool multi = text.compare(k, 3, std::string(3, c)) == 0;
            const std::size_t open = multi ? 3 : 1;
            std::size_t e = k + open;
            for (; e < text.size(); ++e) {
                if (c == '"' && text[e] == '\\') {
                    ++e;
                    continue;
                }
                if (text.compare(e, open, std::string(open, c)) == 0) break;
            }
            e = std::min(text.size(), e + open);
            out.append(text, k, e - k);
            k = e;
            continue;
        }
        if (c == '#') {  // a comment, to the end of the line
            const std::size_t e = std::min(text.size(), text.find('\n', k));
            out.append(text, k, e - k);
            k = e;
            continue;
        }
        if (!token_char(c)) {
            out += c;
            ++k;
            continue;
        }
        std::size_t e = k;
        while (e < text.size() && token_char(text[e])) ++e;
        const std::string tok = text.substr(k, e - k);
        const bool numeric = tok.find_first_not_of("0123456789+-.eE") == std::string::npos &&
                             tok.find_first_of(".eE") != std::string::npos;
        char* end = nullptr;
        const double x = numeric ? std::strtod(tok.c_str(), &end) : 0.0;
        if (numeric && end == tok.c_str() + tok.size() && std::isfinite(x)) out += detail::exact_number(x);
        else out += tok;
        k = e;
    }
    return out;
}

}  // namespace grainca
