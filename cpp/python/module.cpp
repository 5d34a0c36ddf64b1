// grainca._core: the C++ engine as seen from Python. Registration only; names,
// keyword arguments and documentation belong to python/grainca/.
#include <grainca/build_commit.hpp>
#include <grainca/grainca.hpp>
#include <grainca/io/consistency.hpp>
#include <grainca/io/format.hpp>
#include <grainca/io/scene_compare.hpp>

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <cmath>
#include <limits>

namespace py = pybind11;
using namespace grainca;

namespace {

// Python objects (dict, list, str, int, float, bool) -> TOML, naming the key that fails.
TomlValue to_toml_value(const py::handle& o, const std::string& key, int depth = 0) {
    if (depth > scene_max_depth)
        throw SceneError((key.empty() ? "scene" : key) + ": lists and dicts nested more than " +
                         std::to_string(scene_max_depth) + " deep; a scene needs two");
    if (py::isinstance<py::bool_>(o)) return TomlValue(o.cast<bool>());
    if (py::isinstance<py::int_>(o)) {
        try {
            return TomlValue(o.cast<std::int64_t>());
        } catch (const py::cast_error&) {
            throw SceneError(key + " is an integer too large for TOML");
        }
    }
    if (py::isinstance<py::float_>(o)) return TomlValue(o.cast<double>());
    if (py::isinstance<py::str>(o)) return TomlValue(o.cast<std::string>());
    if (py::isinstance<py::dict>(o)) {
        TomlTable t;
        for (auto kv : o.cast<py::dict>()) {
            if (!py::isinstance<py::str>(kv.first)) throw SceneError((key.empty() ? "scene" : key) + " has a key that is not a string");
            const std::string k = kv.first.cast<std::string>();
            t[k] = to_toml_value(kv.second, key.empty() ? k : key + "." + k, depth + 1);
        }
        return TomlValue(t);
    }
    if (py::isinstance<py::list>(o) || py::isinstance<py::tuple>(o)) {
        TomlValue::array_type a;
        for (auto e : o) a.push_back(to_toml_value(e, key, depth + 1));
        return TomlValue(a);
    }
    throw SceneError(key + " has a value of type " + std::string(py::str(py::type::handle_of(o).attr("__name__"))) +
                     ", which a scene cannot hold");
}

py::object to_python(const TomlValue& v) {
    switch (v.type()) {
        case toml::value_t::boolean: return py::bool_(v.as_boolean());
        case toml::value_t::integer: return py::int_(v.as_integer());
        case toml::value_t::floating: return py::float_(v.as_floating());
        case toml::value_t::string: return py::str(v.as_string().str);
        case toml::value_t::array: {
            py::list l;
            for (const auto& e : v.as_array()) l.append(to_python(e));
            return std::move(l);
        }
        case toml::value_t::table: {
            py::dict d;
            for (const auto& kv : v.as_table()) d[py::str(kv.first)] = to_python(kv.second);
            return std::move(d);
        }
        default: return py::none();
    }
}

template <class T>
using Array = py::array_t<T, py::array::c_style | py::array::forcecast>;

template <class T>
std::vector<T> vec(const Array<T>& a) {
    return std::vector<T>(a.data(), a.data() + a.size());
}

// Counters as {name: value}, in the registry's order.
py::dict by_name(const Counters& c) {
    py::dict d;
    for (std::size_t k = 0; k < c.size(); ++k) d[py::str(rule_registry().counters()[k].spec.name)] = c[k];
    return d;
}

// A scene from Python, text or a dict: a new one checked as the executable checks a
// scene file (parse_new_scene: time.end and the snapshots at whole steps); a stored one
// (a file's, to resume or to compare) as the file has it, which grainca <= 0.2.0 let
// end between two steps.
Scene scene_from(const py::object& o, bool stored = false) {
    if (py::isinstance<py::str>(o)) {
        const std::string text = o.cast<std::string>();
        return stored ? parse_stored_scene_text(text) : parse_scene_text(text);
    }
    const TomlValue v = to_toml_value(o, "");
    return stored ? parse_scene(v) : parse_new_scene(v);
}

// Releases the GIL while the engine runs; every observer call takes it back to
// let Ctrl-C through and to report progress.
template <class F>
py::object run_released(const py::object& progress, F&& body) {
    std::optional<py::error_already_set> error;
    Simulation::Observer observe = [&](const Simulation& s) {
        py::gil_scoped_acquire gil;
        if (PyErr_CheckSignals() != 0) {
            error.emplace();
            return false;
        }
        if (!progress.is_none()) {
            try {
                progress(s.steps(), s.time());
            } catch (py::error_already_set& e) {
                error.emplace(std::move(e));
                return false;
            }
        }
        return true;
    };
    py::object result;
    {
        py::gil_scoped_release release;
        const auto n = body(observe);
        py::gil_scoped_acquire gil;
        result = py::int_(n);
    }
    if (error) throw *error;
    return result;
}

}  // namespace

PYBIND11_MODULE(_core, m) {
    m.doc() = "grainca engine (private; use the grainca package)";
    m.attr("__version__") = version();
    m.attr("build_commit") = build_commit();
    m.attr("have_openmp") = have_openmp();
    m.attr("default_threads") = default_threads();
    m.attr("wait_spin_count") = wait_spin_count;
    m.attr("parallel_min_cells") = static_cast<long long>(parallel_min_cells);
    m.def("simd_width", [] { return std::string(simd_width_name()); });

    py::register_exception<SceneError>(m, "SceneError", PyExc_ValueError);

    m.def("parse_scene", [](const py::object& o, bool stored) { return to_python(to_toml(scene_from(o, stored))); },
          py::arg("scene"), py::kw_only(), py::arg("stored") = false);
    m.def("parse_stored_scene", [](const std::string& text) { return to_python(to_toml(parse_stored_scene_text(text))); });
    m.def("parse_scene_file", [](const std::string& path) { return to_python(to_toml(load_scene(path))); });
    m.def("scene_text", [](const py::object& o) { return to_toml_text(scene_from(o)); });

    m.def("philox", [](std::uint64_t seed, std::uint64_t step, std::uint32_t stream, std::uint32_t half,
                       std::uint64_t i, std::uint64_t j) {
        const Words w = philox(seed, step, static_cast<Stream>(stream), half, i, j);
        return py::make_tuple(w[0], w[1], w[2], w[3]);
    });
    py::dict streams;
    for (const StreamSpec& s : rule_registry().streams()) streams[py::str(s.name)] = static_cast<std::uint32_t>(s.id);
    m.attr("streams") = streams;

    // The rule registry (rule.hpp): the rules' tables in step order, and every counter.
    py::list rules, counters;
    for (const RuleEntry& r : rule_registry().rules()) rules.append(py::str(r.table));
    for (const CounterRef& c : rule_registry().counters()) {
        py::dict d;
        d["name"] = c.spec.name;
        d["long_name"] = c.spec.long_name;
        d["words"] = c.spec.words;
        d["per_step"] = c.spec.per_step;
        d["only_with_table"] = c.spec.only_with_table;  // in files only when the scene has its rule's table
        d["rule"] = rule_registry().rules()[c.rule].table;
        counters.append(d);
    }
    m.attr("rules") = py::tuple(rules);
    m.attr("counters") = py::tuple(counters);
    // Which rules a scene switches on: each rule's own on() (rule.hpp), the test
    // Simulation uses to build it, so no front end writes the conditions again.
    m.def("rules_on", [](const py::object& scene) {
        const Scene sc = scene_from(scene);
        py::dict on;
        for (const RuleEntry& r : rule_registry().rules()) on[py::str(r.table)] = r.on(sc);
        return on;
    });
    // A counter's value in a file written before it existed (None: such a file is refused).
    m.def("counter_if_absent", [](const std::string& name, const py::object& scene, std::int64_t steps) -> py::object {
        const CounterRef& ref = rule_registry().counters()[rule_registry().counter_index(name)];
        const CounterSpec& c = ref.spec;
        const Scene sc = scene_from(scene, true);
        if (!counter_in_file(ref, sc)) return py::int_(0);  // files of such a scene never hold it
        if (!c.if_absent) return py::none();
        return py::int_(c.if_absent(sc, steps));
    });

    // The file formats (io/format.hpp) and scene comparison (io/scene_compare.hpp).
    m.attr("format_name") = io::format_name;
    m.attr("format_version") = io::format_version;
    m.attr("snapshot_format_name") = io::snapshot_format_name;
    m.attr("sweep_format_name") = io::sweep_format_name;
    m.def("step_at", static_cast<std::int64_t (*)(double, double)>(&step_at), py::arg("t"), py::arg("dt"),
          "The step count at model time t: t / dt when a whole number of steps, else the first step after t.");
    m.def("checkpoint_fallback_warning", &io::checkpoint_fallback_warning, py::arg("why"), py::arg("used"));
    m.def("snapshot_file_name", &io::snapshot_file_name);
    m.def("snapshot_file_index", &io::snapshot_file_index);
    py::register_exception<io::FileError>(m, "FileError", PyExc_ValueError);
    // A file's content against itself (io/consistency.hpp), as the executable checks it;
    // the arrays are the file's, their shapes already checked by the caller.
    m.def("check_consistency", [](const std::string& path, const std::string& scene_text, const std::string& status,
                                  std::int64_t steps, std::int64_t cycles_done, std::int64_t record_every,
                                  const std::map<std::string, std::uint64_t>& totals, const Array<double>& time,
                                  const Array<std::int64_t>& step, const Array<std::int64_t>& cycle,
                                  const std::map<std::string, Array<std::uint64_t>>& counters, const Array<double>& mean_size,
                                  const Array<std::int64_t>& grading, const Array<double>& size,
                                  const Array<double>& snapshot_time, const Array<std::int64_t>& snapshot_step,
                                  const Array<double>& lattice, const Array<std::int64_t>& outflow_grading,
                                  const Array<std::int64_t>& inflow_grading, const Array<std::int64_t>& lattice_outflow_grading,
                                  const Array<std::int64_t>& lattice_inflow_grading) {
        io::RunFile rf;
        rf.scene_text = scene_text;
        rf.scene = parse_stored_scene_text(scene_text, path + " (attribute scene)");
        rf.status = status;
        rf.progress.steps = steps;
        rf.progress.cycles_done = cycles_done;
        rf.record_every = record_every;
        io::Series& se = rf.series;
        se.time = vec(time);
        se.step = vec(step);
        se.cycle = vec(cycle);
        se.mean_size = vec(mean_size);
        se.grading = vec(grading);
        se.edges = vec(size);
        const auto& all = rule_registry().counters();
        for (std::size_t k = 0; k < all.size(); ++k) {
            const std::string& name = all[k].spec.name;
            if (!totals.count(name) || !counters.count(name)) throw io::FileError(path + ": counter " + name + " is missing");
            rf.progress.counters[k] = totals.at(name);
            se.counters[k] = vec(counters.at(name));
            if (se.counters[k].size() != se.time.size()) throw io::FileError(path + ": /" + name + " does not have one value per record");
        }
        rf.snapshot_time = vec(snapshot_time);
        rf.snapshot_step = vec(snapshot_step);
        // A channel's ([flow]) data have a station axis before z (station, z, x), read
        // here as stations * nz rows, as the executable holds them (io::LatticeShape).
        se.outflow_grading = vec(outflow_grading);
        se.inflow_grading = vec(inflow_grading);
        rf.outflow_now = vec(lattice_outflow_grading);
        rf.inflow_now = vec(lattice_inflow_grading);
        const Index stations = io::file_stations(rf.scene), nz = rf.scene.lattice.nz, nx = rf.scene.lattice.nx,
                    rows = io::record_rows(rf.scene);
        const bool lattice_fits = stations > 0
                                      ? lattice.ndim() == 3 && lattice.shape(0) == stations && lattice.shape(1) == nz &&
                                            lattice.shape(2) == nx
                                      : lattice.ndim() == 2 && lattice.shape(0) == nz && lattice.shape(1) == nx;
        if (!lattice_fits || se.edges.empty() ||
            se.step.size() != se.time.size() || se.cycle.size() != se.time.size() ||
            se.mean_size.size() != se.time.size() * static_cast<std::size_t>(rows) ||
            se.grading.size() != se.time.size() * static_cast<std::size_t>(rows) * se.edges.size() ||
            rf.snapshot_step.size() != rf.snapshot_time.size())
            throw io::FileError(path + ": its datasets do not fit the scene and the series");
        std::vector<double> mean(static_cast<std::size_t>(rows));
        std::vector<std::int64_t> grad(static_cast<std::size_t>(rows) * se.edges.size());
        row_means(lattice.data(), rows, nx, mean.data());
        io::grading_rows(lattice.data(), rows, nx, se.edges, grad.data());
        py::gil_scoped_release release;
        io::check_consistency(rf, mean, grad, path);
    }, py::kw_only(), py::arg("path"), py::arg("scene_text"), py::arg("status"), py::arg("steps"), py::arg("cycles_done"),
       py::arg("record_every"), py::arg("totals"), py::arg("time"), py::arg("step"), py::arg("cycle"), py::arg("counters"),
       py::arg("mean_size"), py::arg("grading"), py::arg("size"), py::arg("snapshot_time"), py::arg("snapshot_step"),
       py::arg("lattice"), py::arg("outflow_grading") = Array<std::int64_t>(), py::arg("inflow_grading") = Array<std::int64_t>(),
       py::arg("lattice_outflow_grading") = Array<std::int64_t>(), py::arg("lattice_inflow_grading") = Array<std::int64_t>());
    m.def("scene_difference", [](const py::object& a, const py::object& b) {
        return io::scene_difference(scene_from(a, true), scene_from(b, true));
    });
    m.attr("sparse_below") = sparse_below;

    py::class_<Simulation>(m, "Simulation")
        .def(py::init([](const py::object& scene, std::optional<py::array_t<double, py::array::c_style | py::array::forcecast>> lattice,
                         int threads, bool stored) {
                 Scene sc = scene_from(scene, stored);
                 std::optional<Lattice> s;
                 if (lattice) {
                     const auto& a = *lattice;
                     if (a.ndim() != 2) throw SceneError("lattice must be a 2-D array (N_z, N_x)");
                     Lattice l(a.shape(0), a.shape(1));
                     std::copy(a.data(), a.data() + a.size(), l.data());
                     s = std::move(l);
                 }
                 py::gil_scoped_release release;
                 return std::make_unique<Simulation>(std::move(sc), std::move(s), threads);
             }),
             py::arg("scene"), py::arg("lattice") = py::none(), py::arg("threads") = 0, py::kw_only(),
             py::arg("stored") = false)
        .def_property_readonly("lattice", [](py::object self) {
            const Lattice& s = self.cast<const Simulation&>().lattice();
            py::array_t<double> a({s.rows(), s.cols()},
                                  {static_cast<py::ssize_t>(s.cols() * sizeof(double)), static_cast<py::ssize_t>(sizeof(double))},
                                  s.data(), self);
            py::detail::array_proxy(a.ptr())->flags &= ~py::detail::npy_api::NPY_ARRAY_WRITEABLE_;
            return a;
        })
        .def_property_readonly("time", &Simulation::time)
        .def_property_readonly("steps", &Simulation::steps)
        .def_property_readonly("cycles_done", &Simulation::cycles_done)
        .def_property_readonly("counters", [](const Simulation& s) { return by_name(s.counters()); })
        .def_property_readonly("last_step_counts", [](const Simulation& s) { return by_name(s.last_step_counts()); })
        .def_property_readonly("segregation_pair_substeps", [](const Simulation& s) {
            const Segregation* r = s.rule<Segregation>();
            const std::vector<std::uint32_t> k = r ? r->pair_substeps() : std::vector<std::uint32_t>{};
            return py::array_t<std::uint32_t>(static_cast<py::ssize_t>(k.size()), k.data());
        })
        .def_property("threads", &Simulation::threads, &Simulation::set_threads)
        .def_property_readonly("threads_used", &Simulation::threads_used)
        .def_property_readonly("scene", [](const Simulation& s) { return to_python(to_toml(s.scene())); })
        .def_property_readonly("scene_text", [](const Simulation& s) { return to_toml_text(s.scene()); })
        .def("row_mean", [](const Simulation& s) {
            const auto m = s.row_mean();
            return py::array_t<double>(static_cast<py::ssize_t>(m.size()), m.data());
        })
        .def("step", [](Simulation& s) { py::gil_scoped_release r; return s.step(); })
        .def("absorbing", [](Simulation& s) { py::gil_scoped_release r; return s.absorbing(); })
        .def("active_cells", [](Simulation& s) { py::gil_scoped_release r; return s.active_cells(); })
        .def("finished", [](Simulation& s) { py::gil_scoped_release r; return s.finished(); })
        .def("step_at", &Simulation::step_at)
        .def("run_to_step", [](Simulation& s, std::int64_t n, const py::object& progress) {
            return run_released(progress, [&](const Simulation::Observer& o) { return s.run_to_step(n, o); });
        }, py::arg("target"), py::arg("progress") = py::none())
        .def("run_cycles", [](Simulation& s, std::int64_t n, const py::object& progress) {
            return run_released(progress, [&](const Simulation::Observer& o) { return s.run_cycles(n, o); });
        }, py::arg("n"), py::arg("progress") = py::none())
        .def("restore", [](Simulation& s, py::array_t<double, py::array::c_style | py::array::forcecast> a,
                           std::int64_t steps, std::int64_t cycles, const std::map<std::string, std::uint64_t>& counters) {
            if (a.ndim() != 2) throw SceneError("lattice must be a 2-D array (N_z, N_x)");
            Lattice l(a.shape(0), a.shape(1));
            std::copy(a.data(), a.data() + a.size(), l.data());
            Progress p;
            p.steps = steps;
            p.cycles_done = cycles;
            for (const auto& [name, value] : counters) p.counters[rule_registry().counter_index(name)] = value;
            s.restore(l, p);
        });
}
