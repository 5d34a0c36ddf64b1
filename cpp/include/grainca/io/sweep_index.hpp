// DIR/index.h5 (docs/sweeps.md): the whole sweep as one netCDF-compatible dataset
// along the swept parameters, so that xarray (engine="h5netcdf") opens it as one
// Dataset. Product mode has one dimension per swept key, named by the dotted key,
// whose coordinate is its values; zip mode has one dimension `member`, with the keys
// as coordinates along it. It holds each member's name, status and error and, when
// the members' records line up, their row means and event counters. It is written
// from what is in DIR alone (sweep_dir.hpp), so `--index-only` rewrites the same file.
// Members of [flow] scenes (docs/flow.md), which share one station count, add a
// dimension `station` (numbered from the inflow) before z, each member's
// station_distance along it, and the deposit, outflow_grading(..., time, z, size).
// After grainca 0.2.0 it carries strings_crc32 (hdf5.hpp) over its string attributes and
// datasets; an index without it (of 0.2.0 and before) is read as before.
#pragma once

#include "sweep_dir.hpp"

#include <algorithm>
#include <limits>
#include <optional>

namespace grainca::io {

constexpr std::int64_t sweep_format_version = 1;

// What the index takes from a complete member's output.
struct MemberSeries {
    std::vector<double> time, z, mean_size;  // mean_size: records x nz, or records x stations x nz
    // A channel's (docs/flow.md): the grading bins' upper edges and what has left the
    // last station by each record (records x nz x bins).
    std::vector<double> size;
    std::vector<std::int64_t> outflow_grading;
    // The per-event counters of the registry (rule_registry().counters()), records each.
    std::vector<std::vector<std::uint64_t>> counters;
};

// The counters an index holds: the per-event ones (the per-step sub-steps are a
// property of each member's steps, not of the sweep) that the members' files hold
// (a counter in files only with its rule's table: if some valid member has it).
inline std::vector<CounterRef> index_counters(const Sweep& sw) {
    std::vector<CounterRef> c;
    for (const CounterRef& r : rule_registry().counters()) {
        const bool in_files = std::any_of(sw.members.begin(), sw.members.end(),
                                          [&](const SweepMember& m) { return m.scene && counter_in_file(r, *m.scene); });
        if (!r.spec.per_step && in_files) c.push_back(r);
    }
    return c;
}

// A member's series (`stations`: its scene's file_stations, 0 for a closed column); a
// counter its file lacks (only_with_table, its scene without the table) is 0.
inline MemberSeries read_member_series(const std::string& path, const std::vector<CounterRef>& counters,
                                       Index stations = 0) {
    using namespace h5;
    Handle f = open_for_reading(path);
    MemberSeries s;
    s.time = read_dataset<double>(f, "time", {-1}, path);
    s.z = read_dataset<double>(f, "z", {-1}, path);
    const long long nt = static_cast<long long>(s.time.size()), nz = static_cast<long long>(s.z.size());
    const long long nc = static_cast<long long>(stations);
    s.mean_size = read_dataset<double>(f, "mean_size", nc > 0 ? std::vector<long long>{nt, nc, nz} : std::vector<long long>{nt, nz}, path);
    if (nc > 0) {
        s.size = read_dataset<double>(f, "size", {-1}, path);
        s.outflow_grading = read_dataset<std::int64_t>(f, "outflow_grading", {nt, nz, static_cast<long long>(s.size.size())}, path);
    }
    for (const CounterRef& c : counters)
        s.counters.push_back(c.spec.only_with_table && !has_attr(f, c.spec.name)
                                 ? std::vector<std::uint64_t>(static_cast<std::size_t>(nt), 0)
                                 : read_dataset<std::uint64_t>(f, c.spec.name, {nt}, path));
    return s;
}

namespace detail {

// A swept key as a netCDF name: its dots become underscores ("segregation_k_s"), so
// that xarray's ds.segregation_k_s and ds.sel(segregation_k_s=...) reach it. Scene
// tables have no underscore, so no two keys share a name. The dotted key stays in the
// variable's attribute `key`. (Index files of grainca <= 0.2.0 used the dotted key.)
inline std::string variable_name(const std::string& key) {
    std::string n = key;
    std::replace(n.begin(), n.end(), '.', '_');
    return n;
}

// A swept key's values as a coordinate: int64 if all are integers, float64 if all
// are numbers, strings if all are strings, else each value's TOML text.
inline h5::Handle write_parameter(hid_t f, const std::string& key, const std::vector<hsize_t>& dims,
                                  const std::vector<TomlValue>& values) {
    bool ints = true, numbers = true, strings = true;
    for (const auto& v : values) {
        ints = ints && v.is_integer();
        numbers = numbers && (v.is_integer() || v.is_floating());
        strings = strings && v.is_string();
    }
    h5::Handle d;
    if (ints) {
        std::vector<std::int64_t> x;
        for (const auto& v : values) x.push_back(v.as_integer());
        d = h5::write_dataset(f, variable_name(key), dims, x.data());
    } else if (numbers) {
        std::vector<double> x;
        for (const auto& v : values) x.push_back(v.is_integer() ? static_cast<double>(v.as_integer()) : v.as_floating());
        d = h5::write_dataset(f, variable_name(key), dims, x.data());
    } else {
        std::vector<std::string> x;
        for (const auto& v : values) x.push_back(strings ? v.as_string().str : show_value(v));
        d = h5::write_strings(f, variable_name(key), dims, x);
    }
    h5::attr_string(d, "long_name", "swept scene key " + key + (ints || numbers || strings ? "" : " (values as TOML)"));
    h5::attr_string(d, "key", key);
    return d;
}

}  // namespace detail

// Writes DIR/index.h5 aside (index.h5.part) and renames it into place.
inline void write_sweep_index(const std::string& dir, const Sweep& sw) {
    using namespace h5;
    quiet();
    check_member_stations(sw);
    // The members' station count (0: closed columns); a channel's data gain a station
    // dimension before z, as in its file.
    Index nc = 0;
    for (const SweepMember& m : sw.members)
        if (m.valid()) {
            nc = file_stations(*m.scene);
            break;
        }
    const std::size_t n = sw.members.size();
    std::vector<std::string> names(n), errors(n);
    std::vector<std::int8_t> status(n, 0);
    std::vector<std::optional<MemberSeries>> series(n);
    const std::vector<CounterRef> counters = index_counters(sw);
    for (std::size_t k = 0; k < n; ++k) {
        const SweepMember& m = sw.members[k];
        names[k] = m.name;
        const MemberStatus st = member_status(dir, m);
        if (st.state == MemberState::complete) {
            try {
                series[k] = read_member_series(member_output_path(dir, m), counters, nc);
                status[k] = 1;
            } catch (const FileError& e) {
                errors[k] = e.what();
            }
        } else {
            errors[k] = st.error.empty() ? read_member_error(dir, m) : st.error;
        }
    }
    // The series stack only if the complete members share their records' times and rows.
    const MemberSeries* first = nullptr;
    bool same_z = true, same_time = true, same_size = true;
    for (const auto& s : series) {
        if (!s) continue;
        if (!first) first = &*s;
        same_z = same_z && s->z == first->z;
        same_time = same_time && s->time == first->time;
        same_size = same_size && s->size == first->size;
    }
    same_time = first && same_z && same_time;
    same_z = first && same_z;

    // The members' [units] (the base's, unless a member varies them): the first valid member's.
    UnitsParams units;
    for (const SweepMember& m : sw.members)
        if (m.valid()) {
            units = m.scene->units;
            break;
        }
    std::vector<hsize_t> pdims;
    for (std::size_t s : sw.shape()) pdims.push_back(static_cast<hsize_t>(s));
    const std::string path = sweep_index_path(dir), part = path + ".part";
    try {
        WriteFile f(part);
        attr_string(f, "format", sweep_format_name);
        attr_scalar<std::int64_t>(f, "format_version", sweep_format_version);
        attr_string(f, "grainca_version", version());
        attr_string(f, "mode", sw.mode == SweepMode::zip ? "zip" : "product");
        attr_string(f, "sweep", sw.text);
        attr_string(f, "title", sw.description.empty() ? "grainca sweep" : sw.description);
        attr_string(f, "source", std::string("grainca ") + version());
        attr_string(f, "Conventions", "CF-1.8");  // CF attributes on z and time, as in a run's file

        // The parameter dimensions, and a way to put a variable on them.
        std::vector<Handle> scales;
        std::string coordinates;  // zip: the keys, as the CF "coordinates" attribute lists them
        if (sw.mode == SweepMode::product) {
            for (const auto& p : sw.parameters) {
                Handle d = detail::write_parameter(f, p.key, {static_cast<hsize_t>(p.values.size())}, p.values);
                make_scale(d, detail::variable_name(p.key));
                scales.push_back(std::move(d));
            }
        } else {
            std::vector<std::int64_t> idx(n);
            for (std::size_t k = 0; k < n; ++k) idx[k] = static_cast<std::int64_t>(k);
            Handle d = write_dataset(f, "member", {static_cast<hsize_t>(n)}, idx.data());
            make_scale(d, "member");
            attr_string(d, "long_name", "member number k (its name is m%04d of k)");
            for (std::size_t j = 0; j < sw.parameters.size(); ++j) {
                std::vector<TomlValue> column;
                for (const auto& m : sw.members) column.push_back(m.values[j]);
                Handle c = detail::write_parameter(f, sw.parameters[j].key, {static_cast<hsize_t>(n)}, column);
                attach(c, d, 0, sw.parameters[j].key);
                coordinates += (coordinates.empty() ? "" : " ") + detail::variable_name(sw.parameters[j].key);
            }
            scales.push_back(std::move(d));
        }
        auto on_parameters = [&](hid_t var, const std::string& what, const std::string& long_name) {
            for (std::size_t i = 0; i < scales.size(); ++i) attach(var, scales[i], static_cast<unsigned>(i), what);
            if (!coordinates.empty()) attr_string(var, "coordinates", coordinates);
            attr_string(var, "long_name", long_name);
        };
        on_parameters(write_strings(f, "name", pdims, names), "name", "member name: DIR/<name>.toml, DIR/<name>.h5");
        on_parameters(write_dataset(f, "status", pdims, status.data()), "status", "1: complete; 0: not run or failed");
        on_parameters(write_strings(f, "error", pdims, errors), "error", "why the member is not complete (empty if none is known)");

        const double nan = std::numeric_limits<double>::quiet_NaN();
        // A channel's stations: a dimension numbered c, and each member's distance of
        // station c down the slope, (c + 1/2) flow.dx (its file's /station), which a
        // swept flow.dx changes.
        Handle ds;
        std::vector<hsize_t> with_station = pdims;
        if (nc > 0) {
            const hsize_t ncs = static_cast<hsize_t>(nc);
            std::vector<std::int64_t> number(ncs);
            for (hsize_t c = 0; c < ncs; ++c) number[c] = static_cast<std::int64_t>(c);
            ds = write_dataset(f, "station", {ncs}, number.data());
            make_scale(ds, "station");
            attr_string(ds, "long_name", "station number c, from the inflow (its distance down the slope: station_distance)");
            with_station.push_back(ncs);
            std::vector<double> distance(n * ncs, nan);
            for (std::size_t k = 0; k < n; ++k)
                if (sw.members[k].valid()) {
                    const double spacing = sw.members[k].scene->params<Advection>()->dx;
                    for (hsize_t c = 0; c < ncs; ++c) distance[k * ncs + c] = (static_cast<double>(c) + 0.5) * spacing;
                }
            Handle d = write_dataset(f, "station_distance", with_station, distance.data());
            on_parameters(d, "station_distance",
                          "distance of the station's centre down the slope over the layer depth H, (c + 1/2) flow.dx "
                          "(NaN: member not valid)");
            attach(d, ds, static_cast<unsigned>(pdims.size()), "station_distance");
            attr_string(d, "units", detail::units_or_one(units.H));
        }
        // Dimensions after the parameters (and time): [station,] z.
        auto attach_rows = [&](hid_t var, unsigned k, const std::string& what, hid_t dz) {
            if (nc > 0) attach(var, ds, k++, what);
            attach(var, dz, k, what);
        };
        if (same_z) {
            const hsize_t nz = first->z.size();
            Handle dz = write_dataset(f, "z", {nz}, first->z.data());
            make_scale(dz, "z");
            attr_string(dz, "long_name", "height of the row centre over the layer depth H, (i + 1/2) / nz");
            detail::cf_coordinate(dz, detail::units_or_one(units.H), "Z");
            attr_string(dz, "positive", "up");
            std::vector<hsize_t> with_z = with_station;
            with_z.push_back(nz);
            if (same_time) {
                const hsize_t nt = first->time.size();
                Handle dt = write_dataset(f, "time", {nt}, first->time.data());
                make_scale(dt, "time");
                attr_string(dt, "long_name", "model time of the record, step * dt");
                detail::cf_time(dt, detail::units_or_one(units.time), true);
                std::vector<hsize_t> with_t = pdims, with_tz = pdims;
                with_t.push_back(nt);
                with_tz.push_back(nt);
                if (nc > 0) with_tz.push_back(static_cast<hsize_t>(nc));
                with_tz.push_back(nz);
                const std::size_t per_record = static_cast<std::size_t>(std::max<Index>(nc, 1)) * nz;
                std::vector<double> mean(n * nt * per_record, nan);
                std::vector<std::vector<std::uint64_t>> count(counters.size(), std::vector<std::uint64_t>(n * nt, 0));
                for (std::size_t k = 0; k < n; ++k)
                    if (series[k]) {
                        std::copy(series[k]->mean_size.begin(), series[k]->mean_size.end(), mean.begin() + k * nt * per_record);
                        for (std::size_t c = 0; c < counters.size(); ++c)
                            std::copy(series[k]->counters[c].begin(), series[k]->counters[c].end(), count[c].begin() + k * nt);
                    }
                auto on_series = [&](hid_t var, const std::string& what, const std::string& long_name, bool rows) {
                    on_parameters(var, what, long_name);
                    attach(var, dt, static_cast<unsigned>(pdims.size()), what);
                    if (rows) attach_rows(var, static_cast<unsigned>(pdims.size() + 1), what, dz);
                };
                {
                    Handle d = write_dataset(f, "mean_size", with_tz, mean.data());
                    on_series(d, "mean_size", "row mean grainsize sbar_i(t) (NaN: member not complete)", true);
                    attr_string(d, "units", detail::units_or_one(units.size));
                }
                for (std::size_t c = 0; c < counters.size(); ++c) {
                    Handle d = write_dataset(f, counters[c].spec.name, with_t, count[c].data());
                    on_series(d, counters[c].spec.name, counters[c].spec.long_name + " (0: member not complete)", false);
                    attr_string(d, "units", "1");
                }
                if (nc > 0 && same_size) {
                    // The deposit: what has left the last station by each record, per row
                    // and size bin, where the members' bins are the same.
                    const hsize_t nb = first->size.size();
                    Handle dsz = write_dataset(f, "size", {nb}, first->size.data());
                    make_scale(dsz, "size");
                    attr_string(dsz, "long_name", "upper edge of the grading bin; bin k holds sizes in (size[k-1], size[k]], bin 0 (0, size[0]]");
                    attr_string(dsz, "units", detail::units_or_one(units.size));
                    std::vector<hsize_t> dims = with_t;
                    dims.push_back(nz);
                    dims.push_back(nb);
                    std::vector<std::int64_t> out(n * nt * nz * nb, 0);
                    for (std::size_t k = 0; k < n; ++k)
                        if (series[k])
                            std::copy(series[k]->outflow_grading.begin(), series[k]->outflow_grading.end(),
                                      out.begin() + k * nt * nz * nb);
                    Handle d = write_dataset(f, "outflow_grading", dims, out.data());
                    on_series(d, "outflow_grading",
                              "cells of the row in each size bin that have left the last station (the outflow, the "
                              "deposit) since step 0, by the record (0: member not complete)",
                              false);
                    attach(d, dz, static_cast<unsigned>(pdims.size() + 1), "outflow_grading");
                    attach(d, dsz, static_cast<unsigned>(pdims.size() + 2), "outflow_grading");
                    attr_string(d, "units", "1");
                }
            } else {
                // The records differ (another time.end, dt or every): only the end lines up.
                const std::size_t per_record = static_cast<std::size_t>(std::max<Index>(nc, 1)) * nz;
                std::vector<double> last(n * per_record, nan);
                for (std::size_t k = 0; k < n; ++k)
                    if (series[k])
                        std::copy(series[k]->mean_size.end() - static_cast<std::ptrdiff_t>(per_record),
                                  series[k]->mean_size.end(), last.begin() + k * per_record);
                Handle d = write_dataset(f, "final_mean_size", with_z, last.data());
                on_parameters(d, "final_mean_size", "row mean grainsize at the member's last record (NaN: member not complete)");
                attr_string(d, "units", detail::units_or_one(units.size));
                attach_rows(d, static_cast<unsigned>(pdims.size()), "final_mean_size", dz);
            }
        }
        // Its strings (attributes, and the names and errors along the swept keys) live in
        // HDF5's global heap, which has no checksum: their CRC-32, as a run's file has.
        attr_scalar<std::uint32_t>(f, "strings_crc32", strings_crc32(f, part));  // the last attribute written
        f.commit();
        publish(part, path);
    } catch (...) {
        std::remove(part.c_str());
        throw;
    }
}

}  // namespace grainca::io
