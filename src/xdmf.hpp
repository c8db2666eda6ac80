// XDMF 2 index documents (private to the output library): a temporal collection of uniform
// grids, each with a time, a topology, a geometry and attributes. particles.xmf and grid.xmf
// are both built with it; they differ only in what goes into each grid.
#pragma once

#include <string>
#include <utility>
#include <vector>

namespace firn::xdmf {

/// <DataItem [Name="name"] Dimensions="dimensions" NumberType="number_type"
/// Precision="precision" Format="format">text</DataItem>. For Format "HDF" the text is
/// file:/dataset (file relative to the index), for "XML" the values themselves.
struct DataItem {
  std::string name;  // "" writes no Name
  std::string dimensions;
  std::string number_type;  // "Float" or "Int"
  int precision = 8;        // bytes
  std::string format;
  std::string text;
};

/// <Attribute Name="name" AttributeType="type" Center="Node"> with one DataItem.
struct Attribute {
  std::string name, type;
  DataItem data;
};

/// One <Grid GridType="Uniform">: a time step of the collection.
struct UniformGrid {
  std::string name;
  double time = 0;
  std::string topology_type;
  std::vector<std::pair<std::string, std::string>> topology_attributes;  // after TopologyType
  std::vector<DataItem> topology_data;  // none: an empty <Topology .../> element
  std::string geometry_type;
  std::vector<DataItem> geometry_data;
  std::vector<Attribute> attributes;
};

/// The document: one Domain holding a temporal collection named `name` of `grids`, in order.
std::string temporal_collection(const std::string& name, const std::vector<UniformGrid>& grids);

/// `value` as the documents write numbers: 17 significant digits (doubles round-trip), "C"
/// locale (no digit grouping, '.' decimal point, whatever locale the application set).
std::string number(double value);

}  // namespace firn::xdmf
