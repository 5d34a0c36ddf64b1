// grainca._core: the C++ engine as seen from Python. Registration only; names,
// keyword arguments and documentation belong to python/grainca/.
#include <grainca/grainca.hpp>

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

Scene scene_from(const py::object& o) {
    if (py::isinstance<py::str>(o)) return parse_scene_text(o.cast<std::string>());
    return parse_scene(to_toml_value(o, ""));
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
    m.attr("have_openmp") = have_openmp();
    m.attr("default_threads") = default_threads();
    m.def("simd_width", [] { return std::string(simd_width_name()); });

    py::register_exception<SceneError>(m, "SceneError", PyExc_ValueError);

    m.def("parse_scene", [](const py::object& o) { return to_python(to_toml(scene_from(o))); });
    m.def("parse_stored_scene", [](const std::string& text) { return to_python(to_toml(parse_stored_scene_text(text))); });
    m.def("parse_scene_file", [](const std::string& path) { return to_python(to_toml(load_scene(path))); });
    m.def("scene_text", [](const py::object& o) { return to_toml_text(scene_from(o)); });

    m.def("philox", [](std::uint64_t seed, std::uint64_t step, std::uint32_t stream, std::uint32_t half,
                       std::uint64_t i, std::uint64_t j) {
        const Words w = philox(seed, step, static_cast<Stream>(stream), half, i, j);
        return py::make_tuple(w[0], w[1], w[2], w[3]);
    });
    py::dict streams;
    for (auto [name, id] : {std::pair{"initial", Stream::initial},
                            {"comminution_break", Stream::comminution_break},
                            {"comminution_fragment", Stream::comminution_fragment},
                            {"segregation", Stream::segregation},
                            {"mixing", Stream::mixing},
                            {"shuffle", Stream::shuffle},
                            {"comminution_events", Stream::comminution_events},
                            {"mixing_events", Stream::mixing_events},
                            {"segregation_substep", Stream::segregation_substep},
                            {"segregation_events", Stream::segregation_events}})
        streams[name] = static_cast<std::uint32_t>(id);
    m.attr("streams") = streams;
    m.attr("sparse_below") = sparse_below;

    py::class_<Simulation>(m, "Simulation")
        .def(py::init([](const py::object& scene, std::optional<py::array_t<double, py::array::c_style | py::array::forcecast>> lattice,
                         int threads) {
                 Scene sc = scene_from(scene);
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
             py::arg("scene"), py::arg("lattice") = py::none(), py::arg("threads") = 0)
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
        .def_property_readonly("crushes", [](const Simulation& s) { return s.counters().crushes; })
        .def_property_readonly("segregation_swaps", [](const Simulation& s) { return s.counters().segregation_swaps; })
        .def_property_readonly("mixing_swaps", [](const Simulation& s) { return s.counters().mixing_swaps; })
        .def_property_readonly("segregation_substeps", [](const Simulation& s) { return s.counters().segregation_substeps; })
        .def_property_readonly("last_substeps", &Simulation::last_substeps)
        .def_property("threads", &Simulation::threads, &Simulation::set_threads)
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
                           std::int64_t steps, std::int64_t cycles, std::uint64_t crushes, std::uint64_t seg, std::uint64_t mix,
                           std::uint64_t substeps) {
            if (a.ndim() != 2) throw SceneError("lattice must be a 2-D array (N_z, N_x)");
            Lattice l(a.shape(0), a.shape(1));
            std::copy(a.data(), a.data() + a.size(), l.data());
            Progress p;
            p.steps = steps;
            p.cycles_done = cycles;
            p.counters = {crushes, seg, mix, substeps};
            s.restore(l, p);
        });
}
