// The rule contract (rule.hpp) at compile time: this rule is complete, and each
// RULE_WITHOUT_* build leaves out one declaration, which RuleRegistry::add must refuse
// with a static_assert naming it (CMakeLists.txt: the tests rule_contract_*).
#include "grainca/rule.hpp"

#include <set>
#include <string>
#include <vector>

namespace {

struct TestParams {
    double k = 1.0;
};

class TestRule : public grainca::Rule {
  public:
    static constexpr const char* table = "test_rule";
    static constexpr int order = 50;
    using Params = TestParams;
    static Params parse(grainca::detail::Reader& r, const grainca::Scene&) { return Params{r.number("k", 1.0)}; }
    static grainca::TomlTable print(const Params& p) { return grainca::TomlTable{{"k", p.k}}; }
#ifndef RULE_WITHOUT_ON
    static bool on(const Params& p, const grainca::Scene&) { return p.k > 0; }
#endif
    static std::vector<grainca::StreamSpec> streams() { return {{"test_rule", static_cast<grainca::Stream>(101)}}; }
#ifndef RULE_WITHOUT_COUNTERS
    static std::vector<grainca::CounterSpec> counters() { return {{"tests", "test events so far", "tests"}}; }
#endif
#ifdef RULE_WITHOUT_ACTIVE
    static constexpr bool can_stop = true;  // but no active()
#endif
    TestRule(const Params&, const grainca::RuleSetup&) {}
    void apply(grainca::StepContext&, std::uint64_t*) override {}
};

}  // namespace

int main() {
    grainca::RuleRegistry registry;
    registry.add<TestRule>();
    return registry.rules().size() == 1 ? 0 : 1;
}
